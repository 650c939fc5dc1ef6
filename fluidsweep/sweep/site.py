"""Site settings: the commands a study runs on this machine or cluster, and its SLURM defaults.

A study file is data. What runs as a command lives here instead: `mpiexec`, the MPI launcher of
cases with ranks_per_case > 1 ("{ranks}" is replaced), and `setup`, the shell lines at the top of
every SLURM job. The file is `--site FILE`, else `$FLUIDSWEEP_SITE`, else
`~/.config/fluidsweep/site.toml` when it exists; without one, cases use the MPI launcher that
matches the running mpi4py (fluidsweep.parallel.launcher), and job scripts put the Python
environment that wrote them first on PATH.
"""

from __future__ import annotations

import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from fluidsweep.errors import StudyError
from fluidsweep.schema import at_least, check_table

DEFAULT_PATH = Path("~/.config/fluidsweep/site.toml")


def _walltime(v):
    parts = v.replace("-", ":").split(":")
    return None if all(p.isdigit() for p in parts) and len(parts) <= 4 else 'must look like "HH:MM:SS"'


# The [slurm] options (fluidsweep.schema): a site file's defaults, which a study's [slurm] overrides.
SLURM: dict[str, tuple] = {
    "queue": (str, None, None, "partition (#SBATCH -p)"),
    "account": (str, None, None, "account to charge (#SBATCH --account)"),
    "walltime": (str, "01:00:00", _walltime, "job time limit (#SBATCH -t)"),
    "cores": (int, None, at_least(1), "cores per job (default: ranks_per_case x 4)"),
    "memory": (str, "8GB", None, "memory per job, e.g. 8GB"),
    "jobs": (int, 1, at_least(1), "worker jobs (--slurm) or nodes (the allocation script)"),
}
EXAMPLE = """\
# ~/.config/fluidsweep/site.toml (or --site FILE, or $FLUIDSWEEP_SITE)
mpiexec = "srun --mpi=pmi2 -n {ranks}"     # the MPI launcher of cases with ranks_per_case > 1
setup = ["module load python/3.11", "source $HOME/venvs/fluidsweep/bin/activate"]  # job set-up
[slurm]                                    # defaults; the study's [slurm] and the flags override
queue = "compute"
account = "myproject"
"""


def check_command(where: str, value) -> str | None:
    if value is None:
        return None
    if not isinstance(value, str) or "{ranks}" not in value:
        raise StudyError(f'{where} = {value!r}: must be a string with "{{ranks}}", e.g. "srun -n {{ranks}}"')
    return value


def check_setup(where: str, value) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(s, str) for s in value):
        raise StudyError(f'{where} = {value!r}: must be a list of shell lines, e.g. ["module load openmpi"]')
    return list(value)


@dataclass
class Site:
    """A site file's settings (all empty without one); `path` is where they came from."""

    path: Path | None = None
    mpiexec: str | None = None
    setup: list[str] = field(default_factory=list)
    slurm: dict = field(default_factory=dict)

    @property
    def source(self) -> str:
        return str(self.path) if self.path else "no site file"


def site_path(given: str | None = None) -> Path | None:
    """--site, else $FLUIDSWEEP_SITE (both must exist), else the default file if there is one."""
    for where, value in (("--site", given), ("$FLUIDSWEEP_SITE", os.environ.get("FLUIDSWEEP_SITE"))):
        if value:
            path = Path(value).expanduser()
            if not path.is_file():
                raise StudyError(f"{where} {value}: no such site file; write one like this:\n{EXAMPLE}")
            return path.resolve()
    default = DEFAULT_PATH.expanduser()
    return default.resolve() if default.is_file() else None


def load_site(given: str | None = None) -> Site:
    path = site_path(given)
    if path is None:
        return Site()
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"site file {path}: not valid TOML: {exc}") from None
    known = {"mpiexec", "setup", "slurm"}
    for key in data:
        if key not in known:
            raise StudyError(f"site file {path}: unknown key {key!r}; known: {', '.join(sorted(known))}")
    try:
        mpiexec = check_command("mpiexec", data.get("mpiexec"))
        setup = check_setup("setup", data.get("setup", []))
        slurm = data.get("slurm", {})
        if not isinstance(slurm, dict):
            raise StudyError("[slurm] must be a table")
        for key in slurm:
            if key not in SLURM:
                raise StudyError(f"unknown key in [slurm] {key!r}; known: {', '.join(SLURM)}")
        check_table("slurm", slurm, SLURM, StudyError)
    except StudyError as exc:
        raise StudyError(f"site file {path}: {exc}") from None
    return Site(path, mpiexec, setup, dict(slurm))


def slurm_options(site: Site, study_given: dict, flags: dict) -> dict:
    """The [slurm] options in force: the site's defaults, then the study's [slurm], then the flags."""
    return check_table("slurm", site.slurm | study_given | flags, SLURM, StudyError)
