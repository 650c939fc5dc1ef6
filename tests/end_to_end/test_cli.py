"""The `fluidsweep` command: exit codes 0 / 1 / 2 / 130, messages without tracebacks, progress lines."""

import importlib
import json
import subprocess
import sys

import pytest

from fluidsweep.cli import BENCHES, VERIFIES, main
from fluidsweep.engine import Simulation

RUN_MODULE = importlib.import_module("fluidsweep.engine.run")  # `run` the function hides it

TINY = ["--set", "run.settle_time=0.002", "--set", "run.duration=0.002", "--set", "run.output_interval=0.001"]
SOFT = ["--set", "numerics.stiffness_scale=1e-9", "--set", "run.settle_time=0.1"]  # sinks > 10 %


def fluidsweep(*args, cwd):
    """Run the command in a fresh interpreter, as a user would."""
    return subprocess.run(
        [sys.executable, "-m", "fluidsweep.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=600,
    )


def test_run_quiet_in_a_subprocess(tmp_path):
    out = tmp_path / "bed"
    done = fluidsweep("run", "test-bed", "--out", str(out), "--quiet", *TINY, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert done.stdout == f"results in {out}\n"
    assert done.stderr == ""  # quiet: no progress
    assert json.loads((out / "summary.json").read_text())["status"] == "ok"


def test_bad_key_in_a_subprocess(tmp_path):
    done = fluidsweep("run", "test-bed", "--set", "particles.radiu=1e-3", cwd=tmp_path)
    assert done.returncode == 2
    assert "Traceback" not in done.stderr
    assert "particles" in done.stderr and "did you mean 'radius'" in done.stderr
    assert done.stdout == ""
    assert not (tmp_path / "runs").exists()  # bad input writes nothing


def run_cli(capsys, *argv):
    code = main(list(argv))
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    return code, captured.out, captured.err


def test_progress_lines_on_a_plain_stream(tmp_path, capsys):
    """stderr captured by pytest is not a terminal: plain "t = " log lines, no carriage returns."""
    out = tmp_path / "bed"
    code, stdout, stderr = run_cli(capsys, "run", "test-bed", "--out", str(out), *TINY)
    assert code == 0
    lines = [line for line in stderr.splitlines() if "t = " in line]
    assert lines and "\r" not in stderr
    assert all(line.startswith("test-bed: t = ") for line in lines)
    assert "(100.0 %)" in lines[-1]  # the last line reports the end
    assert f"results in {out}" in stdout
    assert "steps of" in stdout  # the one-line summary


def test_default_out_is_runs_name(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, stdout, _ = run_cli(capsys, "run", "test-bed", "--quiet", *TINY)
    assert code == 0 and stdout == "results in runs/test-bed\n"
    assert (tmp_path / "runs" / "test-bed" / "summary.json").is_file()


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["run", "no-such-bed"], "no-such-bed"),
        (["run"], "give a SCENE"),
        (["run", "test-bed", "--set", "run.duration"], "table.key=value"),
        (["run", "test-bed", "--set", "run.duration=abc"], "run.duration"),
        (["run", "test-bed", "--set", "gas.cells=[1, 5]"], "gas.cells"),
        (["run", "test-bed", "--set", "liquid.surface_tension=-0.01"], "liquid.surface_tension"),
        (["run", "test-bed", "--set", "liquid.contact_angle=2.0"], "pi/2"),
        (["run", "test-bed", "--set", "numerics.dt=1.0"], "stability bound"),
        (["run", "test-bed", "--set", "particles.count=5000"], "at most"),
    ],
)
def test_bad_input_exits_2(tmp_path, capsys, argv, needle):
    code, stdout, stderr = run_cli(capsys, *argv, "--out", str(tmp_path / "x"))
    assert code == 2
    assert stderr.startswith("error: ") and needle in stderr
    assert "results in" not in stdout


def test_resume_without_checkpoint_exits_2(tmp_path, capsys):
    code, _, stderr = run_cli(capsys, "run", "--resume", str(tmp_path))
    assert code == 2 and "no checkpoint.h5" in stderr


def test_resume_takes_no_scene(tmp_path, capsys):
    code, _, stderr = run_cli(capsys, "run", "test-bed", "--resume", str(tmp_path))
    assert code == 2 and "give no SCENE" in stderr


def test_failing_run_exits_1(tmp_path, capsys):
    out = tmp_path / "soft"
    code, stdout, stderr = run_cli(capsys, "run", "test-bed", "--out", str(out), "--quiet", *SOFT)
    assert code == 1
    assert stderr.startswith("error: run failed: overlap of") and "particle" in stderr
    assert str(out / "summary.json") in stderr
    assert "results in" not in stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "failed" and summary["error"] in stderr


def test_interrupt_exits_130_and_resume_finishes(tmp_path, capsys, monkeypatch):
    """Ctrl-C between two outputs: exit 130, summary "failed"; --resume DIR then completes it."""
    out = tmp_path / "bed"
    real = Simulation.advance

    def advance(self, nsteps):
        real(self, nsteps)
        if self.state.step > 1500:
            raise KeyboardInterrupt

    with monkeypatch.context() as m:
        m.setattr(RUN_MODULE, "MAX_CHUNK", 300)
        m.setattr(Simulation, "advance", advance)
        code, stdout, stderr = run_cli(capsys, "run", "test-bed", "--out", str(out), "--quiet", *TINY)
    assert code == 130 and "interrupted" in stderr and stdout == ""
    assert json.loads((out / "summary.json").read_text())["status"] == "failed"
    code, stdout, _ = run_cli(capsys, "run", "--resume", str(out), "--quiet")
    assert code == 0 and stdout == f"results in {out}\n"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "ok"
    assert summary["steps"] == 2 * round(0.002 / summary["dem_dt"])


@pytest.mark.parametrize(
    "command, needles",
    [("run", ["--out", "--set", "--resume", "--quiet"]), ("bench", [*sorted(BENCHES), *sorted(VERIFIES)]),
     ("verify", sorted(VERIFIES))],
)
def test_help(capsys, command, needles):
    with pytest.raises(SystemExit) as info:
        main([command, "--help"])
    assert info.value.code == 0
    text = capsys.readouterr().out
    for needle in needles:
        assert needle in text


def test_unknown_bench_exits_2(capsys):
    with pytest.raises(SystemExit) as info:
        main(["bench", "no-such-bench"])
    assert info.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


@pytest.mark.parametrize("what", sorted(VERIFIES))
def test_bench_keeps_the_verification_studies_as_aliases(capsys, what):
    """`fluidsweep bench WHAT` for a verification study is `fluidsweep verify WHAT`: the same options."""
    texts = []
    for command in ("verify", "bench"):
        with pytest.raises(SystemExit) as info:
            main([command, what, "--help"])
        assert info.value.code == 0
        text = capsys.readouterr().out.replace(f"fluidsweep {command} {what}", "PROG")
        texts.append(" ".join(text.split()))  # the usage lines wrap at other places
    assert texts[0] == texts[1] and "--out" in texts[0]
