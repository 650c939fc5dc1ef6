#!/bin/bash
#SBATCH --job-name=fluidsweep-quick
#SBATCH --nodes=1
#SBATCH --ntasks-per-node=4
#SBATCH --cpus-per-task=1
#SBATCH --mem=8G
#SBATCH --time=01:00:00
#SBATCH --output=fluidsweep-quick-%j.log

set -euo pipefail
# Site set-up (modules, Python environment): [slurm] setup in the study file.
# module load python openmpi   # adapt to your site

study=${1:-studies/quick.toml}
out=${2:-runs/quick}
mkdir -p "$out"
scheduler="$out/scheduler-$SLURM_JOB_ID.json"
# The scheduler runs on the batch node, without a dashboard.
python -m distributed.cli.dask_scheduler --scheduler-file "$scheduler" --no-dashboard &
scheduler_pid=$!
for _ in $(seq 120); do [ -f "$scheduler" ] && break; sleep 1; done
[ -f "$scheduler" ] || { echo "error: the Dask scheduler did not start" >&2; exit 1; }
# One single-threaded worker per task; each runs its cases as subprocesses (mpiexec if ranks > 1).
srun --overlap python -m distributed.cli.dask_worker --scheduler-file "$scheduler" \
    --nthreads 1 --nworkers 1 --no-dashboard &
workers_pid=$!
status=0
python -m fluidsweep.cli sweep "$study" --out "$out" --scheduler "$scheduler" || status=$?
kill "$workers_pid" "$scheduler_pid" 2>/dev/null || true
exit "$status"
