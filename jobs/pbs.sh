#!/bin/bash
# A sweep under PBS Pro / Torque that checkpoints before its walltime and resubmits itself.
#   qsub -v SWEEP=jobs/example.toml,OUT=sweep-full jobs/pbs.sh
# PBS has no "signal ahead of the limit" option, so a timer in this script sends SIGUSR1 to
# mpirun MARGIN seconds before WALLTIME (keep WALLTIME equal to -l walltime below). mpirun
# forwards it to the ranks, which checkpoint and exit 75; the script then submits its
# successor, which resumes. PBS's own SIGTERM at the limit is handled the same way.
#PBS -N filsed-sweep
#PBS -l select=2:ncpus=32:mpiprocs=32
#PBS -l walltime=12:00:00
#PBS -j oe
#PBS -r y
set -u
cd "${PBS_O_WORKDIR:-.}"
SWEEP=${SWEEP:-jobs/example.toml}
OUT=${OUT:-sweep-full}
PY=${PY:-.venv/bin/python}
WALLTIME=${WALLTIME:-43200}     # seconds, as in -l walltime
MARGIN=${MARGIN:-300}
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1
export OMPI_MCA_odls_base_sigkill_timeout=${OMPI_MCA_odls_base_sigkill_timeout:-10}

if [ -f "$OUT/sweep.json" ]; then
    arguments=(resume "$OUT")
else
    arguments=(run "$SWEEP" --out "$OUT")
fi
mpirun -q "$PY" -m filsed_mpi "${arguments[@]}" &
pid=$!
( sleep $((WALLTIME - MARGIN)); kill -USR1 "$pid" 2>/dev/null ) &
timer=$!
signalled=0
trap 'signalled=1; kill -USR1 "$pid" 2>/dev/null' USR1 TERM INT
while :; do
    wait "$pid"; status=$?
    kill -0 "$pid" 2>/dev/null || break
done
kill "$timer" 2>/dev/null
"$PY" -m filsed_mpi status "$OUT" > /dev/null; remaining=$?
if [ "$remaining" -eq 75 ] && { [ "$status" -eq 75 ] || [ "$signalled" -eq 1 ]; }; then
    echo "$(date -Is) checkpointed; submitting the next part"
    qsub -v "SWEEP=$SWEEP,OUT=$OUT" "${PBS_O_WORKDIR:-.}/jobs/pbs.sh"
    exit 75
fi
exit "$status"
