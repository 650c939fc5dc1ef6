#!/bin/bash
#SBATCH --job-name=fluidsweep-quick
#SBATCH --nodes=1
#SBATCH --ntasks-per-node=4
#SBATCH --cpus-per-task=1
#SBATCH --mem=8G
#SBATCH --time=01:00:00
#SBATCH --output=fluidsweep-quick-%j.log

set -euo pipefail
# Set-up from ~/.config/fluidsweep/site.toml:
source .venv/bin/activate

study=${1:-studies/quick.toml}
out=${2:-runs/quick}
logs="$out/dask-$SLURM_JOB_ID"
mkdir -p "$logs"
scheduler="$logs/scheduler.json"
export DASK_DISTRIBUTED__SCHEDULER__HTTP__ROUTES='[]'  # no HTTP routes without the dashboard
# Dask's housekeeping slowed (fluidsweep.sweep.execute.QUIET_DASK): its wake-ups cost the cases
export DASK_DISTRIBUTED__ADMIN__TICK__INTERVAL=1s
export DASK_DISTRIBUTED__ADMIN__SYSTEM_MONITOR__INTERVAL=5s
export DASK_DISTRIBUTED__WORKER__MEMORY__MONITOR_INTERVAL=2s
export DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False
python -m distributed.cli.dask_scheduler --scheduler-file "$scheduler" --port 0 \
    --no-dashboard --dashboard-address 127.0.0.1:0 >"$logs/scheduler.log" 2>&1 &
scheduler_pid=$!
started=$SECONDS
until [ -s "$scheduler" ]; do
    if ! kill -0 "$scheduler_pid" 2>/dev/null || (( SECONDS - started > 120 )); then
        echo "error: the Dask scheduler did not start; the end of $logs/scheduler.log:" >&2
        tail -n 20 "$logs/scheduler.log" >&2
        kill "$scheduler_pid" 2>/dev/null || true
        exit 1
    fi
    sleep 0.5
done
# One single-threaded worker per task; each runs its cases as subprocesses (mpiexec if ranks > 1).
srun --overlap python -m distributed.cli.dask_worker --scheduler-file "$scheduler" \
    --nthreads 1 --nworkers 1 --no-dashboard --dashboard-address 127.0.0.1:0 \
    >"$logs/workers.log" 2>&1 &
workers_pid=$!
status=0
python -m fluidsweep.cli sweep "$study" --out "$out" --scheduler "$scheduler" \
    --shutdown-cluster || status=$?
# The scheduler and workers are shut down by the sweep; wait for them, or end them on failure.
if [ "$status" -ne 0 ]; then kill "$workers_pid" "$scheduler_pid" 2>/dev/null || true; fi
wait "$workers_pid" "$scheduler_pid" 2>/dev/null || true
exit "$status"
