#!/bin/bash
#SBATCH --job-name=fluidsweep-run
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=1
#SBATCH --mem=8G
#SBATCH --time=01:00:00
#SBATCH --output=fluidsweep-run-%j.log

set -euo pipefail
# Site set-up (modules, Python environment): [slurm] setup in the study file.
# module load python openmpi   # adapt to your site

scene="${1:?usage: sbatch run.sbatch SCENE OUT [--set table.key=value ...]}"
out="${2:?usage: sbatch run.sbatch SCENE OUT [--set table.key=value ...]}"
shift 2
# One slab per rank; the launcher is [execution] mpiexec (srun where the MPI is built for it).
mpiexec -n "$SLURM_NTASKS" python -m fluidsweep.cli run "$scene" --out "$out" --quiet "$@"
