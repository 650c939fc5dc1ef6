"""Site files (issue 18): where the commands a study runs come from, and the study that names its own."""

import json
import sys
from pathlib import Path

import pandas as pd
import pytest

from fluidsweep.cli import main
from fluidsweep.parallel.launcher import find_mpiexec
from fluidsweep.sweep.site import load_site
from fluidsweep.sweep.study import StudyError

STUDY = """name = "s"
scene = "test-bed"
[set]
"run.settle_time" = 0.005
"run.duration" = 0.005
"output.snapshots" = false
[sweep]
"particles.friction" = [0.2]
[execution]
ranks_per_case = 2
retries = 0
"""
# A launcher that records its arguments, then starts the run: under the real mpiexec (a 2-rank run)
# or, with COPY set, as one plain process (what `srun -n 2` without PMI amounts to for one copy).
LAUNCHER = """import os, subprocess, sys
from pathlib import Path
Path(sys.argv[1]).write_text(" ".join(sys.argv[2:]))
ranks, command = sys.argv[2], sys.argv[3:]
real = [] if os.environ.get("COPY") else [*{mpiexec!r}, "-n", ranks]
sys.exit(subprocess.call(real + command))
"""


@pytest.fixture(autouse=True)
def no_user_site(tmp_path, monkeypatch):
    """No ~/.config/fluidsweep/site.toml or $FLUIDSWEEP_SITE of whoever runs the tests."""
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.delenv("FLUIDSWEEP_SITE", raising=False)


def launcher(tmp_path) -> str:
    script = tmp_path / "launcher.py"
    script.write_text(LAUNCHER.format(mpiexec=list(find_mpiexec())))
    return f"{sys.executable} {script} {tmp_path / 'launched'} {{ranks}}"


def test_the_site_file_is_the_flag_then_the_environment_then_the_default(tmp_path, monkeypatch):
    assert load_site().path is None and load_site().mpiexec is None  # no file: nothing set
    default = tmp_path / "home/.config/fluidsweep/site.toml"
    default.parent.mkdir(parents=True)
    default.write_text('mpiexec = "default -n {ranks}"\n')
    assert load_site().mpiexec == "default -n {ranks}" and load_site().path == default
    (tmp_path / "env.toml").write_text('mpiexec = "env -n {ranks}"\n')
    monkeypatch.setenv("FLUIDSWEEP_SITE", str(tmp_path / "env.toml"))
    assert load_site().mpiexec == "env -n {ranks}"
    (tmp_path / "flag.toml").write_text('mpiexec = "flag -n {ranks}"\nsetup = ["module load x"]\n')
    site = load_site(str(tmp_path / "flag.toml"))
    assert site.mpiexec == "flag -n {ranks}" and site.setup == ["module load x"]
    with pytest.raises(StudyError, match="no such site file; write one like this") as err:
        load_site(str(tmp_path / "missing.toml"))
    assert 'mpiexec = "srun --mpi=pmi2 -n {ranks}"' in str(err.value)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('mpiexec = "srun -n 4"\n', "{ranks}"),
        ('setup = "module load x"\n', "list of shell lines"),
        ('launcher = "x"\n', "unknown key 'launcher'"),
        ('[slurm]\nsetup = ["x"]\n', "unknown key in [slurm] 'setup'"),
        ('[slurm]\nwalltime = "soon"\n', "slurm.walltime"),
        ("mpiexec = \n", "not valid TOML"),
    ],
)
def test_site_file_errors_name_the_file_and_the_key(tmp_path, text, message):
    (tmp_path / "site.toml").write_text(text)
    with pytest.raises(StudyError) as err:
        load_site(str(tmp_path / "site.toml"))
    assert message in str(err.value) and str(tmp_path / "site.toml") in str(err.value)


def test_slurm_options_are_the_site_then_the_study_then_the_flags(tmp_path, capsys):
    site = '[slurm]\nqueue = "site-q"\naccount = "acct"\nwalltime = "05:00:00"\n'
    (tmp_path / "site.toml").write_text(site)
    (tmp_path / "s.toml").write_text(STUDY + '[slurm]\nwalltime = "00:10:00"\nmemory = "2GB"\n')
    argv = ["sweep", str(tmp_path / "s.toml"), "--site", str(tmp_path / "site.toml")]
    assert main([*argv, "--write-jobs", str(tmp_path / "jobs"), "--memory", "3GB"]) == 0
    text = (tmp_path / "jobs/sweep.sbatch").read_text().splitlines()
    for line in ("--partition=site-q", "--account=acct", "--time=00:10:00", "--mem=3G"):
        assert f"#SBATCH {line}" in text, line


def test_a_site_launcher_runs_the_two_rank_cases(tmp_path):
    (tmp_path / "site.toml").write_text(f"mpiexec = {json.dumps(launcher(tmp_path))}\n")
    (tmp_path / "s.toml").write_text(STUDY)
    argv = ["sweep", str(tmp_path / "s.toml"), "--out", str(tmp_path / "out"), "--workers", "1", "--quiet"]
    assert main([*argv, "--site", str(tmp_path / "site.toml")]) == 0
    assert (tmp_path / "launched").read_text().startswith("2 ")  # the site's command, given {ranks} = 2
    row = pd.read_parquet(tmp_path / "out/results.parquet").iloc[0]
    assert row["status"] == "ok" and row["ranks"] == 2


def test_a_trusted_study_launcher_is_printed_first_and_its_ranks_are_checked(tmp_path, capsys, monkeypatch):
    """The study's own mpiexec runs only with --trust-study-commands; one copy is not a 2-rank run."""
    monkeypatch.setenv("COPY", "1")  # the launcher starts the run once, without MPI
    command = launcher(tmp_path)
    (tmp_path / "s.toml").write_text(STUDY + f"mpiexec = {json.dumps(command)}\n")
    argv = ["sweep", str(tmp_path / "s.toml"), "--out", str(tmp_path / "out"), "--workers", "1", "--quiet"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "[execution] mpiexec" in err and f"mpiexec = {json.dumps(command)}" in err
    assert not (tmp_path / "launched").exists() and not (tmp_path / "out").exists()

    assert main([*argv, "--trust-study-commands"]) == 1  # the case fails: see below
    err = capsys.readouterr().err
    assert err.index("--trust-study-commands:") < err.index(command)  # shown before it ran
    assert Path(tmp_path / "launched").read_text().startswith("2 ")
    row = pd.read_parquet(tmp_path / "out/results.parquet").iloc[0]
    assert row["status"] == "failed" and row["ranks"] == 1
    assert "ranks = 1, but ranks_per_case = 2" in row["error"] and "srun --mpi=pmi2" in row["error"]
