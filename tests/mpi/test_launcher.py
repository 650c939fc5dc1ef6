"""The MPI launcher lookup (fluidsweep/parallel/launcher.py): the launcher beside the Python, then
above mpi4py's libmpi, then on PATH, each used only when its `--version` names the library's MPI
family. Fake launchers (shell scripts printing a real launcher's first version line) stand in for
the MPIs that this machine does not have; the library is this interpreter's real one."""

import os
import sys
from pathlib import Path

import pytest

from fluidsweep.parallel import launcher as ln

HYDRA = "HYDRA build details:\n    Version: 5.0.2"
OPEN_MPI = "mpiexec (Open MPI) 4.1.4"


def fake(directory: Path, text: str) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / "mpiexec"
    path.write_text(f"#!/bin/sh\necho '{text}'\n")
    path.chmod(0o755)
    return path


@pytest.fixture
def world(tmp_path, monkeypatch):
    """A Python at tmp/env/bin/python whose mpi4py loads MPICH from tmp/site/lib, and a PATH of tmp/path."""
    monkeypatch.delenv("FLUIDSWEEP_MPIEXEC", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path / "path"))
    library = str(tmp_path / "site" / "lib" / "libmpi.so.12")
    monkeypatch.setattr(ln, "mpi_library", lambda python: (library, "MPICH Version: 5.0.2"))
    for cached in (ln.find_mpiexec, ln._launcher_family):
        cached.cache_clear()
    yield tmp_path
    for cached in (ln.find_mpiexec, ln._launcher_family):
        cached.cache_clear()


def test_the_families_of_real_version_texts():
    assert ln.family(HYDRA) == "MPICH"
    assert ln.family(OPEN_MPI) == "Open MPI"
    assert ln.family("mpirun (Open MPI) 5.0.3\n\nReport bugs to https://www.open-mpi.org") == "Open MPI"
    assert ln.family("Intel(R) MPI Library for Linux* OS, Version 2021.10 Build") == "Intel MPI"
    assert ln.family("MPICH Version:      5.0.2\nMPICH Release date: ...") == "MPICH"


def test_open_mpi_on_path_is_refused_for_an_mpich_mpi4py(world):
    fake(world / "path", OPEN_MPI)
    with pytest.raises(ln.LauncherError, match=r"path/mpiexec \(on PATH\) is Open MPI.*pip install mpich"):
        ln.find_mpiexec(str(world / "env" / "bin" / "python"))


def test_the_launcher_beside_the_python_comes_before_path(world):
    fake(world / "path", OPEN_MPI)
    beside = fake(world / "env" / "bin", HYDRA)
    assert ln.find_mpiexec(str(world / "env" / "bin" / "python")) == (str(beside),)


def test_the_site_mpi_above_the_library_comes_before_path(world):
    fake(world / "path", HYDRA)
    site = fake(world / "site" / "bin", HYDRA)
    assert ln.find_mpiexec(str(world / "env" / "bin" / "python")) == (str(site),)


def test_a_matching_launcher_on_path_is_used(world):
    on_path = fake(world / "path", HYDRA)
    assert ln.find_mpiexec(str(world / "env" / "bin" / "python")) == (str(on_path),)


def test_no_launcher_at_all_says_what_to_install(world):
    with pytest.raises(ln.LauncherError, match="no mpiexec found; install an MPI for this Python"):
        ln.find_mpiexec(str(world / "env" / "bin" / "python"))


def test_the_environment_override_wins(world, monkeypatch):
    monkeypatch.setenv("FLUIDSWEEP_MPIEXEC", "srun --mpi=pmi2")
    assert ln.find_mpiexec(str(world / "env" / "bin" / "python")) == ("srun", "--mpi=pmi2")


def test_open_mpi_gets_oversubscribe_and_root_flags(world, monkeypatch):
    monkeypatch.setattr(ln, "mpi_library", lambda python: ("", "Open MPI v4.1.4, package: Debian"))
    launcher = fake(world / "path", OPEN_MPI)
    command = ln.mpiexec_command(3, oversubscribe=True, python=str(world / "env" / "bin" / "python"))
    root = ["--allow-run-as-root"] if os.geteuid() == 0 else []
    assert command == [str(launcher), "--oversubscribe", *root, "-n", "3"]


def test_this_interpreter_has_a_matching_launcher():
    """With the [test] extra installed (the mpich wheel), the real lookup finds hydra."""
    ln.find_mpiexec.cache_clear()
    command = ln.find_mpiexec(sys.executable)
    assert ln._launcher_family(command[0]) == ln.family(ln.mpi_library(sys.executable)[1])
