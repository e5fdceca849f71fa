#!/bin/bash
# jobs/slurm.sh with the ranks launched by srun itself (the site's PMI) instead of mpirun:
#   SWEEP=jobs/example.toml OUT=sweep-full sbatch jobs/slurm-srun.sh
# Use it where mpirun cannot launch on the allocation, or where the site asks for srun
# (docs/clusters.md, "Slurm: mpirun or srun"). The checkpoint and requeue logic is
# jobs/slurm.sh's. PMI: SLURM_MPI_TYPE (default pmix). Debian 12's Slurm 22.05 offers pmix
# (pmix_v4), pmi2, cray_shasta and none (`srun --mpi=list`); its Open MPI 4.1 talks PMIx only
# (its MPI_Init fails under pmi2 and none), so pmix it is here.
#
# Signal path (measured, Slurm 22.05 + Open MPI 4.1.4 on one node):
# - `--signal=B:USR1@300` (5 minutes before the limit) or `scancel --signal=USR1 --batch JOB`
#   reach this batch shell only. The trap sends USR1 to srun, which forwards it to every task
#   (`scancel --signal=USR1 $SLURM_JOB_ID.0`, the step, works as well); each rank stops after
#   its current step, checkpoints and exits 75; srun returns 75 at once (mpirun takes 2 x
#   odls_base_sigkill_timeout there) and the job requeues itself.
# - Never send SIGTERM or SIGINT to srun: it answers "forcing job termination" and SIGKILLs
#   the tasks at once, before they checkpoint. The trap turns TERM and INT into USR1.
# - The limit's SIGTERM (or a plain scancel) goes to every process of the job: the ranks get
#   it directly, checkpoint and exit 75 within Slurm's KillWait; `filsed_mpi status` decides.
# - A rank that dies (SIGKILL, OOM) makes the PMIx server cancel the step within about 1 s;
#   an unhandled exception is an MPI_Abort, which ends the step too.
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
MPI_TYPE=${SLURM_MPI_TYPE:-pmix}
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1

if [ -f "$OUT/sweep.json" ]; then
    arguments=(resume "$OUT")
else
    arguments=(run "$SWEEP" --out "$OUT")
fi
echo "$(date -Is) job ${SLURM_JOB_ID:-?} restart ${SLURM_RESTART_COUNT:-0}: srun --mpi=$MPI_TYPE ${arguments[*]}"
pid=
signalled=0
trap 'signalled=1; [ -n "$pid" ] && kill -USR1 "$pid" 2>/dev/null' USR1 TERM INT
srun --mpi="$MPI_TYPE" "$PY" -m filsed_mpi "${arguments[@]}" &
pid=$!
[ "$signalled" -eq 1 ] && kill -USR1 "$pid" 2>/dev/null
while :; do
    wait "$pid"; status=$?
    kill -0 "$pid" 2>/dev/null || break    # wait returned early because a trap ran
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
