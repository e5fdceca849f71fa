#!/bin/bash
# Run (or resume) a sweep on this machine.
#   jobs/local.sh [SWEEP.toml] [DIR]        defaults: jobs/example.toml, sweep-local; NP ranks
#   NP=2 jobs/local.sh jobs/default.toml my-sweep
# Ctrl-C or SIGTERM: every rank checkpoints its task and the script exits 75; run it again to
# resume. (mpirun itself would turn SIGTERM/SIGINT into a kill 1 s later, so this script
# forwards them to mpirun as SIGUSR1, which mpirun passes on to the ranks: docs/clusters.md, "Open MPI notes".)
set -u
SWEEP=${1:-jobs/example.toml}
OUT=${2:-sweep-local}
NP=${NP:-$(nproc)}
PY=${PY:-.venv/bin/python}
export OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1
export OMPI_ALLOW_RUN_AS_ROOT=${OMPI_ALLOW_RUN_AS_ROOT:-1}
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=${OMPI_ALLOW_RUN_AS_ROOT_CONFIRM:-1}

if [ -f "$OUT/sweep.json" ]; then
    arguments=(resume "$OUT")
else
    arguments=(run "$SWEEP" --out "$OUT")
fi
mpirun -q -n "$NP" "$PY" -m filsed_mpi "${arguments[@]}" &
pid=$!
trap 'kill -USR1 "$pid" 2>/dev/null' INT TERM USR1
while :; do
    wait "$pid"; status=$?
    kill -0 "$pid" 2>/dev/null || break    # wait returned early because a trap ran
done
if [ "$status" -eq 75 ]; then
    echo "jobs/local.sh: interrupted, every task checkpointed; run again to resume $OUT" >&2
fi
exit "$status"
