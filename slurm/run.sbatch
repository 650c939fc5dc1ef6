#!/bin/bash
#SBATCH --job-name=fluidsweep-run
#SBATCH --ntasks=1
#SBATCH --cpus-per-task=1
#SBATCH --mem=8G
#SBATCH --time=01:00:00
#SBATCH --output=fluidsweep-run-%j.log

set -euo pipefail
# Set-up from ~/.config/fluidsweep/site.toml:
source .venv/bin/activate

scene="${1:?usage: sbatch run.sbatch SCENE OUT [--set table.key=value ...]}"
out="${2:?usage: sbatch run.sbatch SCENE OUT [--set table.key=value ...]}"
shift 2
python -m fluidsweep.cli run "$scene" --out "$out" --quiet "$@"
