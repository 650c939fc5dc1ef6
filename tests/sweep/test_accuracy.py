"""`fluidsweep accuracy`: the changes, errors, costs and recommendation of a study with [variants].

A synthetic study (test-bed with [gas] and [liquid], 2 surface tensions x 2 velocities, six
variants) is written with the sweep's own writers: cases from a real `Study`, directories by
`cases.prepare`, tables by `tables.write_tables`. Only the runs are synthetic, with numbers chosen
so that every expected value is worked out by hand:
- mixing rates k +- 0.1 /s (a bed that did not mix: 0, error 0), set in the summaries;
- u_mf +- its error, set in the umf.parquet the sweep wrote (its hinge fit is tested elsewhere);
- the pressure drop of each case's window: 8 batches of 10 samples, batch b at m + d_b +- a_b
  (alternating sample by sample), d_b = +-delta and a_b = a1, a2 alternating with b. Then the batch
  means are m +- delta, so se(mean) = delta sqrt(8/7) / sqrt(8) = delta / sqrt(7); the batch
  variances v_b = delta^2 + a_b^2 alternate, s = sqrt(mean v_b), and the std's linearised batch
  values v_b / (2 s) alternate between x and y, so se(std) = |x - y| / (2 sqrt(7)); the std itself
  is sqrt(80 / 79 mean v_b);
- the timed loop's step_time_s per case.
"""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pandas as pd
import pytest

from fluidsweep.analysis import accuracy
from fluidsweep.cli import main
from fluidsweep.errors import ReportError
from fluidsweep.io.files import write_json, write_parquet
from fluidsweep.sweep import cases as cs
from fluidsweep.sweep.study import BASE, Study
from fluidsweep.sweep.studyrun import StudyRun
from fluidsweep.sweep.tables import write_tables

GAMMAS, VELOCITIES = (0.0, 0.01), (0.4, 0.6)
SETTLE, STARTUP, DT_OUT = 0.02, 0.01, 1e-3
N_STARTUP, N_BATCH, N_BATCHES = 10, 10, 8  # rows in the start-up (left out), per batch, batches
VARIANTS = {
    "stiff": {"numerics.stiffness_scale": 0.01},
    "cells-fine": {"gas.cells": [4, 8]},
    "cells-coarse": {"gas.cells": [2, 4]},
    "simple": {"numerics.gas_algorithm": "simple"},
    "substeps-5": {"numerics.gas_substeps": 5},
    "skin": {"numerics.neighbor_skin": 0.2},
}
SE_K = 0.1
# mixing rate k [1/s] per (variant, gamma, U); None: the fit was unresolved; 0: the bed did not mix
BASE_K = {(0.0, 0.4): 2.0, (0.0, 0.6): 3.0, (0.01, 0.4): 1.0, (0.01, 0.6): 1.5}
K_CHANGE = {"cells-fine": 0.05, "cells-coarse": -0.5}
K_SPECIAL = {("cells-coarse", 0.01, 0.4): 0.0, ("skin", 0.01, 0.6): None}
FAILED = ("cells-fine", 0.0, 0.6)
# u_mf [m/s] and its error per (variant, gamma); None: not located
UMF = {BASE: (0.350, 0.420), "stiff": (0.352, 0.421), "cells-fine": (0.349, 0.420),
       "cells-coarse": (0.300, 0.360), "simple": (0.350, 0.420), "substeps-5": (0.351, 0.419),
       "skin": (0.350, None)}
UMF_ERR = (0.010, 0.012)
# pressure drop: mean m [Pa] by gamma, delta and (a1, a2) per variant
P_MEAN = {0.0: 900.0, 0.01: 950.0}
P_SHIFT = {"cells-fine": 0.5, "cells-coarse": -30.0}
P_DELTA, P_AMPLITUDES = 2.0, {BASE: (10.0, 20.0), "simple": (20.0, 30.0)}
# timed loop [s] per case: the base's by velocity, times the variant's factor ("stiff": by velocity)
STEP_BASE = {0.4: 10.0, 0.6: 20.0}
COST = {"stiff": {0.4: 3.0, 0.6: 2.0}, "cells-fine": 1.8, "cells-coarse": 0.5, "simple": 3.0,
        "substeps-5": 1.5, "skin": 1.0}
AUTO_SUBSTEPS = 20  # what "auto" resolved to in the base's runs


def rate_of(variant, gamma, u):
    if (variant, gamma, u) in K_SPECIAL:
        return K_SPECIAL[(variant, gamma, u)]
    return BASE_K[(gamma, u)] + K_CHANGE.get(variant, 0.0)


def amplitudes(variant):
    return P_AMPLITUDES.get(variant, P_AMPLITUDES[BASE])


def pressure_window(variant, gamma) -> np.ndarray:
    m = P_MEAN[gamma] + P_SHIFT.get(variant, 0.0)
    a = amplitudes(variant)
    sign = np.array([1.0, -1.0] * (N_BATCH // 2))
    return np.concatenate([m + P_DELTA * (-1) ** b + a[b % 2] * sign for b in range(N_BATCHES)])


def pressure_by_hand(variant) -> tuple[float, float, float]:
    """(std, se(mean), se(std)) of `pressure_window` as the module docstring derives them."""
    a1, a2 = amplitudes(variant)
    v = (P_DELTA**2 + a1**2, P_DELTA**2 + a2**2)
    s = math.sqrt(sum(v) / 2)
    n = N_BATCH * N_BATCHES
    se_std = abs(v[0] - v[1]) / (2 * s) / (2 * math.sqrt(7))
    return math.sqrt(n / (n - 1) * s * s), P_DELTA / math.sqrt(7), se_std


def step_time(variant, u):
    factor = COST.get(variant, 1.0)
    return STEP_BASE[u] * (factor[u] if isinstance(factor, dict) else factor)


def write_study(root, variants=VARIANTS):
    """The synthetic study into `root`, through the sweep's writers."""
    definition = Study.from_dict({
        "name": "accuracy-test", "scene": "test-bed",
        "set": {"run.settle_time": SETTLE, "run.duration": DT_OUT * (N_STARTUP + N_BATCH * N_BATCHES),
                "run.output_interval": DT_OUT, "gas.startup_time": STARTUP},
        "sweep": {"liquid.surface_tension": list(GAMMAS), "gas.inlet_velocity": list(VELOCITIES)},
        "variants": variants,
    })
    StudyRun(definition, root, client=None)  # writes study.json as the sweep does
    cases, records, series = {}, {}, {}
    for case in definition.cases():
        cid, directory = case.case_id, cs.prepare(root, case)
        variant = case.params.get("variant", BASE)
        gamma, u = case.params["liquid.surface_tension"], case.params["gas.inlet_velocity"]
        record = {"status": "ok", "error": None, "attempts": 1, "wall_time_s": 99.0,
                  "log": None, "case_dir": f"cases/{cid}"}
        if (variant, gamma, u) == FAILED:
            record |= {"status": "failed", "error": "injected", "summary": None}
            cases[cid], records[cid] = case, record
            continue
        window = pressure_window(variant, gamma)
        t = SETTLE + DT_OUT * np.arange(N_STARTUP + window.size)
        dp = np.concatenate([np.full(N_STARTUP, 5000.0), window])  # the start-up must be left out
        series[cid] = pd.DataFrame({"t": t, "pressure_drop_pa": dp, "segregation_intensity": 0.3})
        k = rate_of(variant, gamma, u)
        summary = {
            "status": "ok", "scene_hash": cid, "ranks": 1, "n_particles": 60,
            "step_time_s": step_time(variant, u), "warm_up_time_s": 50.0, "wall_time_s": 99.0,
            "gas_substeps": 5 if variant == "substeps-5" else AUTO_SUBSTEPS,
            "pressure_drop_mean_pa": float(window.mean()), "pressure_drop_std_pa": float(window.std(ddof=1)),
            "mixing_rate_per_s": math.nan if k is None else k,
            "mixing_rate_stderr": SE_K if k else math.nan,
            "mixing_fit_status": "unresolved" if k is None else "no_mixing" if k == 0 else "ok",
        }
        write_json(directory / "summary.json", summary)
        cases[cid], records[cid] = case, record | {"summary": summary}
    write_tables(root, cases, records, series, definition.options)
    umf = pd.read_parquet(root / "umf.parquet")
    for i, row in umf.iterrows():
        value = UMF[row.get("variant", BASE)][GAMMAS.index(row["surface_tension"])]
        umf.loc[i, ["u_mf", "u_mf_err"]] = (value, UMF_ERR[GAMMAS.index(row["surface_tension"])])
        umf.loc[i, "u_mf_status"] = "below_range" if value is None else "located"
    write_parquet(root / "umf.parquet", umf)
    return root


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    return write_study(tmp_path_factory.mktemp("accuracy") / "study")


@pytest.fixture(scope="module")
def done(study, tmp_path_factory):
    out = tmp_path_factory.mktemp("out")
    return out, accuracy.write_accuracy([study], out)


def row(table, setting, output, condition, reference=BASE):
    rows = table[(table["setting"] == setting) & (table["reference"] == reference)
                 & (table["output"] == output) & (table["condition"] == condition)]
    assert len(rows) == 1, (setting, reference, output, condition)
    return rows.iloc[0]


def test_the_base_constant_is_the_studys():
    assert accuracy.BASE == BASE


def test_mixing_rate_changes_and_errors_equal_the_hand_values(done):
    """coarse against the base, wet: k (0 +- 0, 1.0 +- 0.1) against (1.0 +- 0.1, 1.5 +- 0.1):
    means 0.5 and 1.25, change -0.75, se sqrt(0.05^2 + (sqrt(0.02) / 2)^2), z_max 1 / 0.1 = 10."""
    table = done[1]["table"]
    wet = row(table, "cells-coarse", "mixing_rate", "wet")
    se_s, se_r = 0.1 / 2, math.sqrt(0.02) / 2
    assert wet["cases"] == 2
    assert wet["mean"] == pytest.approx(0.5, rel=1e-12)
    assert wet["reference_mean"] == pytest.approx(1.25, rel=1e-12)
    assert wet["change"] == pytest.approx(-0.75, rel=1e-12)
    assert wet["change_se"] == pytest.approx(math.hypot(se_s, se_r), rel=1e-12)
    assert wet["rel_change"] == pytest.approx(0.5 / 1.25 - 1, rel=1e-12)
    assert wet["rel_change_se"] == pytest.approx(math.hypot(se_s / 1.25, 0.5 * se_r / 1.25**2), rel=1e-12)
    assert wet["z_max"] == pytest.approx(10.0, rel=1e-12)
    assert not wet["within_noise"]
    dry = row(table, "cells-coarse", "mixing_rate", "dry")  # 1.5, 2.5 against 2, 3: -0.5 +- 0.1
    assert dry["change"] == pytest.approx(-0.5, rel=1e-12)
    assert dry["change_se"] == pytest.approx(0.1, rel=1e-12)
    fine = row(table, "cells-fine", "mixing_rate", "dry")  # its U = 0.6 case failed: one case left
    assert fine["cases"] == 1 and fine["change"] == pytest.approx(0.05, rel=1e-9)
    assert fine["change_se"] == pytest.approx(math.sqrt(0.02), rel=1e-12) and fine["within_noise"]
    skin = row(table, "skin", "mixing_rate", "wet")  # its U = 0.6 fit unresolved: one case left
    assert skin["cases"] == 1 and skin["change"] == 0.0 and skin["z_max"] == 0.0


def test_umf_and_pressure_changes_equal_the_hand_values(done):
    table = done[1]["table"]
    umf = row(table, "cells-coarse", "u_mf", "wet")
    assert umf["cases"] == 1 and umf["change"] == pytest.approx(0.360 - 0.420, rel=1e-12)
    assert umf["change_se"] == pytest.approx(math.hypot(0.012, 0.012), rel=1e-12)
    assert not any((table["setting"] == "skin") & (table["output"] == "u_mf") & (table["condition"] == "wet"))
    std, se_mean, se_std = pressure_by_hand(BASE)
    mean = row(table, "cells-coarse", "pressure_drop_mean", "dry")  # two cases, each -30 Pa
    assert mean["reference_mean"] == pytest.approx(900.0, rel=1e-12)
    assert mean["change"] == pytest.approx(-30.0, rel=1e-9)
    assert mean["change_se"] == pytest.approx(math.hypot(se_mean, se_mean) / math.sqrt(2), rel=1e-9)
    simple_std, _, simple_se_std = pressure_by_hand("simple")
    spread = row(table, "simple", "pressure_drop_std", "wet")
    assert spread["reference_mean"] == pytest.approx(std, rel=1e-9)
    assert spread["change"] == pytest.approx(simple_std - std, rel=1e-9)
    assert spread["change_se"] == pytest.approx(math.hypot(se_std, simple_se_std) / math.sqrt(2), rel=1e-9)
    assert not spread["within_noise"]


def test_cost_is_the_ratio_of_summed_step_times(done):
    """stiff: 3x at U = 0.4 (10 s) and 2x at 0.6 (20 s): (30 + 40) / (10 + 20), not the mean ratio 2.5;
    the failed case of cells-fine leaves its pair out of the cost too."""
    table = done[1]["table"]
    assert row(table, "stiff", "mixing_rate", "dry")["cost_ratio"] == pytest.approx(70 / 30, rel=1e-12)
    fine = row(table, "cells-fine", "u_mf", "dry")
    assert fine["cost_ratio"] == pytest.approx(1.8, rel=1e-12) and fine["cost_cases"] == 1
    coarse = row(table, "cells-coarse", "pressure_drop_std", "wet")
    assert coarse["cost_ratio"] == pytest.approx(0.5, rel=1e-12)


def test_knobs_and_their_most_accurate_settings_come_from_the_study(done):
    knobs = {k.label: k for k in done[1]["knobs"]}
    assert knobs["numerics.stiffness_scale"].settings == {BASE: {"numerics.stiffness_scale": 1e-3},
                                                          "stiff": {"numerics.stiffness_scale": 0.01}}
    assert knobs["numerics.stiffness_scale"].best == "stiff"
    assert knobs["gas.cells"].settings == {BASE: {"gas.cells": [3, 6]}, "cells-fine": {"gas.cells": [4, 8]},
                                           "cells-coarse": {"gas.cells": [2, 4]}}
    assert knobs["gas.cells"].best == "cells-fine"
    assert knobs["numerics.gas_algorithm"].best == "simple"
    assert knobs["numerics.gas_substeps"].settings[BASE] == {"numerics.gas_substeps": AUTO_SUBSTEPS}
    assert knobs["numerics.gas_substeps"].text[BASE] == f"auto ({AUTO_SUBSTEPS} used)"
    assert knobs["numerics.gas_substeps"].best == "substeps-5"
    skin = knobs["numerics.neighbor_skin"]
    assert skin.best is None and "no direction for numerics.neighbor_skin" in skin.why


def test_against_the_most_accurate_setting(done):
    """The base against stiff is the base-against-stiff rows with the sign turned; coarse against
    fine: (1.5 against 2.05, U = 0.4 only: the fine U = 0.6 case failed)."""
    table = done[1]["table"]
    back = row(table, BASE, "u_mf", "dry", reference="stiff")
    assert back["change"] == pytest.approx(-row(table, "stiff", "u_mf", "dry")["change"], rel=1e-12)
    assert back["cost_ratio"] == pytest.approx(30 / 70, rel=1e-12)
    coarse = row(table, "cells-coarse", "mixing_rate", "dry", reference="cells-fine")
    assert coarse["cases"] == 1 and coarse["change"] == pytest.approx(1.5 - 2.05, rel=1e-12)
    assert set(table.loc[table["reference"] != BASE, "reference"]) == {"stiff", "cells-fine", "simple",
                                                                       "substeps-5"}


def test_the_recommendation_is_the_cheapest_setting_within_noise(done):
    """stiffness, cells, substeps: the base is within noise of the most accurate and cheapest (coarse
    cells are cheaper but change k by -0.5 +- 0.1); the algorithm: the base's std of the pressure drop
    differs from SIMPLE's beyond noise, so SIMPLE; the skin has no direction, so none."""
    out, result = done
    chosen = {r["knob"]: r["chosen"] for r in result["recommendations"]}
    assert chosen == {"numerics.stiffness_scale": BASE, "gas.cells": BASE, "numerics.gas_algorithm": "simple",
                      "numerics.gas_substeps": BASE, "numerics.neighbor_skin": None}
    text = (out / "accuracy.md").read_text()
    assert "## Recommended settings" in text and "the cheapest one" in text and "<= 2 SE" in text
    assert "**numerics.gas_algorithm: simple (simple)**" in text
    assert "numerics.neighbor_skin: no recommendation (no direction for numerics.neighbor_skin" in text


def test_files_are_written_and_the_figure_plots_the_table(done):
    out, result = done
    table = result["table"]
    assert pd.read_csv(out / "accuracy.csv").shape == table.shape
    pd.testing.assert_frame_equal(pd.read_parquet(out / "accuracy.parquet"), table)
    cases = pd.read_csv(out / "accuracy_cases.csv")
    assert set(cases.columns) >= {"match", "value", "value_ref", "change", "change_se"}
    assert (out / "accuracy.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "<svg" in (out / "accuracy.svg").read_text()
    panels = {p["output"]: p for p in result["figure"]["panels"]}
    assert list(panels) == list(accuracy.OUTPUTS)
    for output, panel in panels.items():
        for point in panel["points"]:
            expect = row(table, point["setting"], output, point["condition"])
            assert point["cost_ratio"] == expect["cost_ratio"]
            assert point["rel_change_pct"] == pytest.approx(100 * abs(expect["rel_change"]), rel=1e-12)
    left = [n for n in result["notes"] if "left out" in n]
    assert "accuracy-test: mixing_rate, skin: 1 of 4 left out (fit unresolved 1)" in left
    assert "accuracy-test: u_mf, skin: 1 of 2 left out (u_mf below_range 1)" in left


def test_missing_tables_skip_their_outputs_with_a_note(study, tmp_path, capsys):
    root = tmp_path / "bare"
    shutil.copytree(study, root)
    (root / "umf.parquet").unlink()
    (root / "mixing.parquet").unlink()
    assert main(["accuracy", str(root), "--out", str(tmp_path / "o")]) == 0
    printed = capsys.readouterr().out
    assert "no umf.parquet: u_mf skipped" in printed and "no mixing.parquet: mixing_rate skipped" in printed
    table = pd.read_csv(tmp_path / "o" / "accuracy.csv")
    assert set(table["output"]) == {"pressure_drop_mean", "pressure_drop_std"}
    assert "no umf.parquet" in (tmp_path / "o" / "accuracy.md").read_text()


def test_two_studies_give_rows_each_and_pool_the_cost(study, tmp_path):
    """The same study twice under another name: each row twice, the pooled cost and the choice unchanged."""
    other = tmp_path / "other"
    shutil.copytree(study, other)
    record = json.loads((other / "study.json").read_text())
    (other / "study.json").write_text(json.dumps(record | {"name": "copy"}))
    studies = [accuracy.load_study(study), accuracy.load_study(other)]
    knobs = accuracy.knobs_of(studies)
    table, _ = accuracy.accuracy_table(studies, knobs)
    assert set(table["study"]) == {"accuracy-test", "copy"}
    assert (table["study"] == "copy").sum() == (table["study"] == "accuracy-test").sum()
    assert accuracy.setting_cost(studies, "stiff") == pytest.approx(70 / 30, rel=1e-12)
    chosen = {r["knob"]: r["chosen"] for r in accuracy.recommend(table, knobs, studies)}
    assert chosen["numerics.gas_algorithm"] == "simple" and chosen["gas.cells"] == BASE


def test_a_study_without_variants_exits_2_with_a_clear_message(tmp_path, capsys):
    plain = write_study(tmp_path / "plain", variants={})
    assert main(["accuracy", str(plain), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "has no [variants]" in err and "add a [variants] table" in err
    assert main(["accuracy", str(tmp_path / "nowhere"), "--out", str(tmp_path / "o")]) == 2
    assert "no such study directory" in capsys.readouterr().err


def same_analysis(root, done):
    """The analysis of the study in `root` is the fixture's, but for the study's name."""
    studies = [accuracy.load_study(root)]
    knobs = accuracy.knobs_of(studies)
    assert {k.label: (k.settings, k.best) for k in knobs} == {
        k.label: (k.settings, k.best) for k in done[1]["knobs"]}
    table, _ = accuracy.accuracy_table(studies, knobs)
    pd.testing.assert_frame_equal(table.drop(columns="study"), done[1]["table"].drop(columns="study"))
    chosen = {r["knob"]: r["chosen"] for r in accuracy.recommend(table, knobs, studies)}
    assert chosen == {r["knob"]: r["chosen"] for r in done[1]["recommendations"]}
    return studies[0]


def test_a_study_of_an_older_version_reads_its_study_file_and_the_summaries(study, done, tmp_path):
    """A study.json without variants and a results.parquet without step_time_s and gas_substeps (a
    sweep of an older version): the variants from the study file that study.json names (dotted keys
    quoted or as nested tables), the costs and "auto" from the cases' summaries."""
    old = tmp_path / "old"
    shutil.copytree(study, old)
    source = tmp_path / "knobs.toml"
    lines = ["[variants]"]
    for name, overrides in VARIANTS.items():
        ((key, value),) = overrides.items()
        key = key if name == "stiff" else f'"{key}"'  # stiff's unquoted: a nested table
        lines.append(f"{name} = {{ {key} = {json.dumps(value)} }}")
    source.write_text("\n".join(lines) + "\n")
    record = json.loads((old / "study.json").read_text())
    del record["variants"]
    (old / "study.json").write_text(json.dumps(record | {"name": "old", "source": str(source)}))
    results = pd.read_parquet(old / "results.parquet")
    write_parquet(old / "results.parquet", results.drop(columns=["step_time_s", "gas_substeps"]))
    assert same_analysis(old, done).variants == VARIANTS
    source.unlink()
    with pytest.raises(ReportError, match="records no variants .* put the study file back there"):
        accuracy.load_study(old)


def test_a_study_kept_without_its_cases_scenes_reads_study_json(study, done, tmp_path):
    """The cases' scene.toml are not kept in the tree (.gitignore): the variants are study.json's
    and the base's values its scene and [set] resolved again."""
    kept = tmp_path / "kept"
    shutil.copytree(study, kept)
    for scene in kept.glob("cases/*/scene.toml"):
        scene.unlink()
    loaded = same_analysis(kept, done)
    assert loaded.variants == VARIANTS and loaded.name == "accuracy-test"


@pytest.mark.slow
def test_a_real_study_with_two_variants_end_to_end(tmp_path, capsys):
    """`fluidsweep sweep` of test-bed (60 spheres, gas at 1.2 m/s for 0.1 s after a 0.02 s pour), dry
    and at 0.01 N/m, base and two variants (6 real cases), then `fluidsweep accuracy`: every value
    in the table is the study's own (results.parquet, mixing.parquet) and every cost the ratio of the
    cases' step_time_s. Costs a minute or two of CPU once the kernels are cached (each case's run is
    ~2 s of stepping), several more on a cold cache: slow."""
    study = tmp_path / "tiny.toml"
    study.write_text(
        'name = "tiny"\nscene = "test-bed"\n[set]\n"run.duration" = 0.1\n"run.output_interval" = 0.002\n'
        '"output.snapshots" = false\n"gas.inlet_velocity" = 1.2\n'
        '[sweep]\n"liquid.surface_tension" = [0.0, 0.01]\n'
        '[variants]\nstiff = { "numerics.stiffness_scale" = 0.002 }\n'
        'dt-half = { "numerics.dt_safety" = 0.1 }\n'
    )
    out = tmp_path / "study"
    assert main(["sweep", str(study), "--out", str(out), "--workers", "2", "--quiet"]) == 0
    assert main(["accuracy", str(out), "--out", str(tmp_path / "acc")]) == 0
    printed = capsys.readouterr().out
    table = pd.read_parquet(tmp_path / "acc" / "accuracy.parquet")
    results = pd.read_parquet(out / "results.parquet").set_index(["variant", "surface_tension"])
    assert results["status"].eq("ok").all()
    assert set(table.loc[table["reference"] == BASE, "setting"]) == {"stiff", "dt-half"}
    knobs = {k.label: k.best for k in accuracy.knobs_of([accuracy.load_study(out)])}
    assert knobs == {"numerics.stiffness_scale": "stiff", "numerics.dt_safety": "dt-half"}
    for r in table[table["reference"] == BASE].itertuples():
        gamma = 0.0 if r.condition == "dry" else 0.01
        column = {"pressure_drop_mean": "pressure_drop_mean_pa", "pressure_drop_std": "pressure_drop_std_pa",
                  "mixing_rate": "mixing_rate_per_s"}[r.output]
        assert r.cases == 1
        assert r.mean == results.loc[(r.setting, gamma), column]
        assert r.reference_mean == results.loc[(BASE, gamma), column]
        spent = results.loc[(r.setting, gamma), "step_time_s"] / results.loc[(BASE, gamma), "step_time_s"]
        assert r.cost_ratio == pytest.approx(spent, rel=1e-12)
    assert {"pressure_drop_mean", "pressure_drop_std"} <= set(table["output"])
    assert "u_mf" not in set(table["output"])  # one velocity locates no u_mf: said in the notes
    assert "u_mf, base: 2 of 2 left out (u_mf not_enough_data 2)" in printed
    assert (tmp_path / "acc" / "accuracy.png").is_file() and "## Recommended settings" in (
        tmp_path / "acc" / "accuracy.md").read_text()
