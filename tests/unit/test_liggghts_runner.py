"""`bench.liggghts.run_liggghts` against a stand-in executable: the benches' folders are relative
(`--out bench-results/...`) while LIGGGHTS runs inside its work folder, so every path it is given
must hold from there (a relative -log path made LIGGGHTS 3.8 abort: "Cannot open universe log
file")."""

from __future__ import annotations

import os
import sys
from pathlib import Path

from fluidsweep.bench import liggghts

# Writes the "Loop time" lines of `run nwarm` and `run nrun` to the -log file, as LIGGGHTS does,
# and fails as LIGGGHTS does when that path cannot be opened from its working folder.
FAKE = """#!{python}
import sys
args = sys.argv[1:]
log = args[args.index("-log") + 1]
var = {{args[i + 1]: args[i + 2] for i, a in enumerate(args) if a == "-var"}}
try:
    with open(log, "w") as f:
        for steps in (var["nwarm"], var["nrun"]):
            f.write(f"Loop time of 0.5 on 1 procs for {{steps}} steps with 2000 atoms\\n")
except OSError:
    print("ERROR on proc 0: Cannot open universe log file")
    sys.exit(1)
"""


def test_run_liggghts_from_a_relative_work_folder(tmp_path, monkeypatch):
    bin_dir, decks, cwd = tmp_path / "bin", tmp_path / "decks", tmp_path / "cwd"
    for d in (bin_dir, decks, cwd):
        d.mkdir()
    exe = bin_dir / "liggghts"
    exe.write_text(FAKE.format(python=sys.executable))
    exe.chmod(0o755)
    (decks / "in.bench").write_text("# stand-in deck\n")
    (cwd / "lattice.data").write_text("")
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    monkeypatch.setenv(liggghts.DECK_ENV, str(decks))
    monkeypatch.chdir(cwd)

    m = liggghts.run_liggghts("lattice.data", E=66e6, dt=3.4e-6, skin=1e-4, width=0.03, nrun=200,
                              workdir=Path("bench-results") / "lig")

    assert (cwd / "bench-results" / "lig" / "log.bench").is_file()
    assert (cwd / "bench-results" / "lig" / "in.bench").is_file()
    # the last Loop line is the timed one: 2000 atoms x 200 steps in 0.5 s
    assert m["steps"] == 200 and m["atoms"] == 2000
    assert m["particle_steps_per_s"] == 2000 * 200 / 0.5
