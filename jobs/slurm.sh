#!/bin/bash
# A sweep under Slurm that checkpoints ahead of its time limit and requeues itself.
#   SWEEP=jobs/example.toml OUT=sweep-full sbatch jobs/slurm.sh
# 5 minutes before the limit Slurm sends SIGUSR1 to this batch shell only (B:); the trap
# passes it to mpirun, which forwards SIGUSR1 to every rank; each rank stops its task after
# the current step, writes a checkpoint and exits 75 (EX_TEMPFAIL), mpirun returns 75 and the
# job requeues itself. The requeued job finds OUT/sweep.json and resumes. If the limit's
# SIGTERM comes first (or a plain scancel), Slurm sends it to every process of the job, so the
# ranks get it directly and checkpoint too; mpirun then returns 1, so `filsed_mpi status`
# (75 while work remains) decides; a plain scancel is not undone by a requeue. Preempt by hand with `scancel --signal=USR1 --batch JOB`
# (the path tests/test_slurm.py checks). Ranks launched by srun instead: jobs/slurm-srun.sh.
#SBATCH --job-name=filsed-sweep
#SBATCH --ntasks=64
#SBATCH --cpus-per-task=1
#SBATCH --time=12:00:00
#SBATCH --signal=B:USR1@300
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --output=filsed-sweep-%j.out
set -u
SWEEP=${SWEEP:-jobs/example.toml}
OUT=${OUT:-sweep-full}
PY=${PY:-.venv/bin/python}
MAX_REQUEUES=${MAX_REQUEUES:-20}
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1
# What this does (measured, Open MPI 4.1.4; docs/clusters.md, "Open MPI notes"): when mpirun
# kills its ranks (it got SIGTERM, or a rank exited non-zero: 75 counts) it sends them SIGCONT,
# SIGTERM this many seconds later and SIGKILL as long again later (default 1 s). Slurm's own
# SIGTERM (time limit, plain scancel) reaches the ranks directly and at once, so 10 s gives a
# rank 20 s to finish its step and checkpoint before mpirun's SIGKILL (Slurm's KillWait, 30 s
# by default, is the outer bound). The price: after the ranks exit 75, mpirun returns only
# 2 x 10 s later (1.3 s with the default), time the job holds its nodes idle.
export OMPI_MCA_odls_base_sigkill_timeout=${OMPI_MCA_odls_base_sigkill_timeout:-10}

if [ -f "$OUT/sweep.json" ]; then
    arguments=(resume "$OUT")
else
    arguments=(run "$SWEEP" --out "$OUT")
fi
echo "$(date -Is) job ${SLURM_JOB_ID:-?} restart ${SLURM_RESTART_COUNT:-0}: ${arguments[*]}"
pid=
signalled=0
# installed before mpirun starts, so an early signal cannot kill this shell (and with it the
# requeue); one that comes before mpirun exists is passed on as soon as it does
trap 'signalled=1; [ -n "$pid" ] && kill -USR1 "$pid" 2>/dev/null' USR1 TERM INT
mpirun -q "$PY" -m filsed_mpi "${arguments[@]}" &
pid=$!
[ "$signalled" -eq 1 ] && kill -USR1 "$pid" 2>/dev/null
while :; do
    wait "$pid"; status=$?
    kill -0 "$pid" 2>/dev/null || break
done
"$PY" -m filsed_mpi status "$OUT" > /dev/null; remaining=$?
if [ "$status" -eq 75 ] || { [ "$signalled" -eq 1 ] && [ "$remaining" -eq 75 ]; }; then
    # A plain `scancel JOB` ends here too (Slurm's SIGTERM reaches every process; the ranks
    # checkpoint), and requeueing would undo the cancel. Slurm then shows the job COMPLETING
    # with Reason=None; at the time limit it says Reason=TimeLimit (measured, Slurm 22.05).
    if scontrol -o show job "$SLURM_JOB_ID" 2>/dev/null | grep -q 'JobState=COMPLETING Reason=None '; then
        echo "$(date -Is) cancelled: checkpointed, not requeueing (submit again to resume)"
    elif [ "${SLURM_RESTART_COUNT:-0}" -lt "$MAX_REQUEUES" ]; then
        echo "$(date -Is) checkpointed; requeueing"
        scontrol requeue "$SLURM_JOB_ID"
    fi
    exit 75
fi
exit "$status"
