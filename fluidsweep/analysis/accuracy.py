"""`fluidsweep accuracy DIR [DIR ...] --out FOLDER`: what each numerical knob of a study's
[variants] changes in the headline outputs, against what it costs (issue 14).

Knobs. A variant's overrides are its table in the study file's [variants], as study.json records it
(or, for a study.json an older sweep wrote, as the study file it names gives it); the variants that
change the same keys are the settings of one knob, and the base (the [set] alone) is a setting of
every knob. The most accurate setting is the one whose value lies furthest in the direction
DIRECTIONS gives its key ("auto" counts as the value the runs used, RESOLVED); a key missing there
leaves its knob unranked.

Outputs (OUTPUTS), per matched case, dry (gamma = 0) and wet apart:
- mixing_rate: k of mixing.parquet with its fit's standard error; a bed that did not mix (fit
  status no_mixing) has k = 0 and error 0; a fit without a rate (unresolved, too short) is left out;
- u_mf: the fluctuation u_mf of umf.parquet and its error, located lines only (a line: the swept
  values but the gas velocity);
- pressure_drop_mean, pressure_drop_std: results.parquet's, over the run's window (t_gas +
  gas.startup_time on), their standard errors by batch means of the case's series in
  timeseries.parquet (`analysis.batches.batch_errors`, BATCHES batches), which no table carries.
A case matches a case of the reference where every swept value but the variant is the same; only ok
cases with a value and an error enter.

A setting S against a reference R (the base, or the knob's most accurate setting) over the N matched
cases i of one output and condition, with values s_i +- a_i and r_i +- b_i (independent runs and
cases; the variants' runs start from one bed, so where they stay correlated this overstates se):
  change = S - R = mean_i (s_i - r_i), with S = mean_i s_i and R = mean_i r_i (unweighted: the cases
    differ in gamma and U, so an inverse-variance mean would assume one change that need not exist);
  se = sqrt(se_S^2 + se_R^2), se_S = sqrt(sum_i a_i^2) / N, se_R = sqrt(sum_i b_i^2) / N;
  rel_change = S / R - 1, rel_change_se = |S / R| sqrt((se_S / S)^2 + (se_R / R)^2);
  within_noise: |change| <= NOISE_SIGMAS se;
  z_max = max_i |s_i - r_i| / sqrt(a_i^2 + b_i^2): large under a small mean change, the cases
    changed in opposite directions;
  cost_ratio = sum_i t(S) / sum_i t(R), t = step_time_s (the timed loop, JIT warm-up excluded),
    over the ok cases matched in that condition.

Recommendation, per knob: the cheapest setting (its step time over the base's, pooled over the
matched cases of every study) whose every change against the most accurate setting (each output,
dry and wet, in each study) is within noise.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from fluidsweep.analysis.batches import batch_errors
from fluidsweep.analysis.derived import VARIANT, bed_keys, swept_columns
from fluidsweep.analysis.report import load_tables, markdown_table
from fluidsweep.errors import MissingData, ReportError, SceneError
from fluidsweep.io.files import write_parquet, write_text
from fluidsweep.io.readers import read_scene, read_summary, read_table
from fluidsweep.scene import Scene

BASE = "base"  # sweep.study.BASE: the variant of the [set] alone
NOISE_SIGMAS = 2.0  # within noise: |change| <= 2 standard errors
BATCHES = 8  # batch means of a case's pressure-drop window
DRY, WET = "dry", "wet"
# scene key -> where its more accurate values lie: "larger", "smaller", or its values from the least
# to the most accurate. A list value (gas.cells) counts as the product of its entries.
DIRECTIONS = {
    "numerics.stiffness_scale": "larger",  # stiffer: nearer the material's own Young's modulus
    "numerics.dt_safety": "smaller",
    "numerics.dt": "smaller",
    "gas.cells": "larger",  # more cells
    "numerics.gas_substeps": "smaller",  # DEM steps per gas step: fewer, the gas steps more often
    "numerics.gas_algorithm": ("piso", "simple"),  # SIMPLE iterates every gas step to gas_tolerance
    "numerics.gas_tolerance": "smaller",
    "numerics.gas_piso_correctors": "larger",
    "particles.count": "larger",
}
RESOLVED = {"numerics.gas_substeps": "gas_substeps", "numerics.dt": "dem_dt"}  # "auto": results' column
OUTPUTS = {  # name -> (label, unit)
    "mixing_rate": ("mixing rate k", "1/s"),
    "u_mf": ("u_mf", "m/s"),
    "pressure_drop_mean": ("mean Δp", "Pa"),
    "pressure_drop_std": ("std Δp", "Pa"),
}


@dataclass
class StudyData:
    """One study directory read for the comparison. `variants`: name -> overrides
    (`recorded_variants`); `values` has a row per variant, matched case,
    output (variant, match, condition, output, value, se, reason: None where it enters, else why not),
    `costs` one per ok case (variant, match, condition, step_time_s)."""

    name: str
    root: Path
    variants: dict[str, dict]
    values: pd.DataFrame
    costs: pd.DataFrame
    results: pd.DataFrame
    base: dict = field(default_factory=dict)  # the base's resolved scene, "table.key" -> value
    notes: list[str] = field(default_factory=list)

    @property
    def usable(self) -> pd.DataFrame:
        return self.values[self.values["reason"].isna()]


def _text(value) -> str:
    return f"{value:.10g}" if isinstance(value, float | np.floating) else str(value)


def _match(frame: pd.DataFrame, keys: list[str]) -> pd.Series:
    """The matched-case key of each row: its values of `keys` as text ("" without keys)."""
    text = [", ".join(f"{k} = {_text(r[k])}" for k in keys) for r in frame[keys].to_dict("records")]
    return pd.Series(text, index=frame.index, dtype=object)


def _condition(frame: pd.DataFrame) -> np.ndarray:
    return np.where(frame["surface_tension"].to_numpy(dtype=float) == 0, DRY, WET)


VALUE_COLUMNS = ["variant", "match", "condition", "output", "value", "se", "reason"]


def _long(frame, keys, output, value, se, reason) -> pd.DataFrame:
    return pd.DataFrame({
        "variant": frame[VARIANT].to_numpy(), "match": _match(frame, keys).to_numpy(),
        "condition": _condition(frame), "output": output, "value": np.asarray(value, dtype=float),
        "se": np.asarray(se, dtype=float), "reason": reason,
    })


def _mixing_values(mixing: pd.DataFrame, keys) -> pd.DataFrame:
    rate = mixing["mixing_rate_per_s"].to_numpy(dtype=float)
    still = (mixing["mixing_fit_status"] == "no_mixing").to_numpy()
    se = np.where(still, 0.0, mixing["mixing_rate_stderr"].to_numpy(dtype=float))
    ok = (mixing["status"] == "ok").to_numpy()
    reason = np.where(~ok, "case " + mixing["status"].astype(str),
                      np.where(np.isfinite(rate) & np.isfinite(se), None,
                               "fit " + mixing["mixing_fit_status"].astype(str)))
    return _long(mixing, keys, "mixing_rate", rate, se, reason)


def _umf_values(umf: pd.DataFrame, keys) -> pd.DataFrame:
    located = (umf["u_mf_status"] == "located").to_numpy()
    reason = np.where(located, None, "u_mf " + umf["u_mf_status"].astype(str))
    return _long(umf, [*keys, "surface_tension"], "u_mf", umf["u_mf"], umf["u_mf_err"], reason)


def pressure_errors(results: pd.DataFrame, timeseries: pd.DataFrame) -> pd.DataFrame:
    """Per case: batch-means standard errors of its pressure drop's mean and std over the run's
    window (t >= gas_start_s + startup_s), and why there are none (None where there are)."""
    window = timeseries.merge(results[["case_id", "gas_start_s", "startup_s"]], on="case_id")
    window = window[window["t"] >= window["gas_start_s"] + window["startup_s"].fillna(0.0) - 1e-9]
    series = {cid: g["pressure_drop_pa"].to_numpy(dtype=float)
              for cid, g in window.sort_values("t", kind="stable").groupby("case_id")}
    rows = []
    for cid in results["case_id"]:
        dp = series.get(cid, np.empty(0))
        dp = dp[np.isfinite(dp)]
        if dp.size < 2 * BATCHES:
            rows.append((math.nan, math.nan, f"{dp.size} pressure samples, fewer than {2 * BATCHES}"))
        else:
            rows.append((*batch_errors(dp, BATCHES), None))
    return pd.DataFrame(rows, columns=["se_mean", "se_std", "why"], index=results.index)


def _pressure_values(results, timeseries, keys) -> pd.DataFrame:
    err = pressure_errors(results, timeseries)
    ok = (results["status"] == "ok").to_numpy()
    frames = []
    for output, column, se in (("pressure_drop_mean", "pressure_drop_mean_pa", "se_mean"),
                               ("pressure_drop_std", "pressure_drop_std_pa", "se_std")):
        value = results[column].to_numpy(dtype=float)
        reason = np.where(~ok, "case " + results["status"].astype(str),
                          np.where(np.isfinite(value), err["why"].to_numpy(dtype=object),
                                   "no pressure-drop statistics"))
        frames.append(_long(results, keys, output, value, err[se], reason))
    return pd.concat(frames, ignore_index=True)


def load_study(root) -> StudyData:
    """A study directory's values per variant, case and output, and its cases' costs (ReportError
    for a directory that is not a study with variants; an output its tables lack is noted)."""
    root = Path(root)
    results, timeseries = load_tables(root)
    if VARIANT not in results:
        raise ReportError(
            f"{root}: the study has no [variants] (results.parquet has no variant column); `fluidsweep "
            "accuracy` compares each variant with the base: add a [variants] table to the study file "
            "(README, Studies) and run the sweep"
        )
    path = root / "study.json"
    record = json.loads(path.read_text()) if path.is_file() else {}
    for column in ("step_time_s", *RESOLVED.values()):
        if column not in results:  # a table written before results.parquet carried it
            results[column] = _from_summaries(results, root, column)
    keys = [c for c in swept_columns(results) if c != VARIANT]
    variants = recorded_variants(record, path)
    notes, frames = [], []
    mixing = read_table(root / "mixing.parquet")
    if mixing is None:
        notes.append(f"{root}: no mixing.parquet: mixing_rate skipped")
    else:
        frames.append(_mixing_values(mixing, keys))
    umf = read_table(root / "umf.parquet")
    if umf is None:
        notes.append(f"{root}: no umf.parquet: u_mf skipped")
    else:
        frames.append(_umf_values(umf, [c for c in bed_keys(results) if c != VARIANT]))
    if "pressure_drop_pa" in timeseries:
        frames.append(_pressure_values(results, timeseries, keys))
    else:
        notes.append(f"{root}: the time series have no pressure_drop_pa (no gas): the pressure drop skipped")
    ok = results[(results["status"] == "ok") & np.isfinite(results["step_time_s"].to_numpy(dtype=float))]
    costs = pd.DataFrame({"variant": ok[VARIANT].to_numpy(), "match": _match(ok, keys).to_numpy(),
                          "condition": _condition(ok), "step_time_s": ok["step_time_s"].to_numpy(float)})
    values = pd.concat(frames, ignore_index=True) if frames else pd.DataFrame(columns=VALUE_COLUMNS)
    return StudyData(record.get("name", root.name), root, variants, values, costs, results,
                     base_scene(results, root, record), notes)


def base_scene(results: pd.DataFrame, root: Path, record: dict) -> dict:
    """The base's resolved scene as "table.key": a base case's scene.toml, else study.json's scene
    and [set] resolved again (a study folder kept without its cases' scenes); {} without either."""
    for case_dir in results.loc[results[VARIANT] == BASE, "case_dir"]:
        if (root / case_dir / "scene.toml").is_file():
            return _flat(read_scene(root / case_dir))
    try:
        return _flat(Scene.from_toml(record["scene"], record.get("set", {})).to_dict())
    except (KeyError, SceneError):  # no study.json, or its base scene file is gone
        return {}


def _from_summaries(results: pd.DataFrame, root: Path, column: str) -> np.ndarray:
    """`column` of each ok case's summary.json (NaN where it has none)."""
    out = np.full(len(results), math.nan)
    for i, (status, case_dir) in enumerate(zip(results["status"], results["case_dir"], strict=True)):
        if status == "ok" and (root / case_dir / "summary.json").is_file():
            value = read_summary(root / case_dir).get(column)
            out[i] = math.nan if value is None else value
    return out


def _flat(scene: dict) -> dict:
    """A resolved scene's keys as "table.key" (top-level keys as they are)."""
    out = {}
    for table, value in scene.items():
        if isinstance(value, dict):
            out |= {f"{table}.{k}": v for k, v in value.items()}
        else:
            out[table] = value
    return out


def recorded_variants(record: dict, path: Path) -> dict[str, dict]:
    """The study's [variants] (name -> overrides as "table.key"): study.json's, or, where an older
    sweep did not record them, those of the study file it names (`source`)."""
    if "variants" in record:
        return record["variants"]
    source = Path(record.get("source") or "")
    try:
        table = tomllib.loads(source.read_text()).get("variants", {})
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise ReportError(
            f"{path} records no variants (missing, or an older sweep wrote it), and the study file "
            f"{str(source)!r} cannot be read ({exc}): put the study file back there, or run "
            "`fluidsweep sweep STUDY.toml --out DIR` again with this version (complete cases are "
            "skipped; study.json is rewritten)"
        ) from None
    return {name: _flat(overrides) for name, overrides in table.items()}


def setting(study: StudyData, name: str, keys) -> tuple[dict, str]:
    """Setting `name` of a study for scene keys `keys`: ({key: value}, as text). The value is the
    variant's override, else the base's (`base_scene`; None where unknown); "auto" of a RESOLVED key
    is the median of what the setting's ok cases used ("auto (20 used)" in the text)."""
    results = study.results
    ok = results[(results[VARIANT] == name) & (results["status"] == "ok")]
    values, texts = {}, []
    for key in keys:
        written = study.variants.get(name, {}).get(key, study.base.get(key))
        auto = written == "auto" and RESOLVED.get(key) in ok
        used = ok[RESOLVED[key]].to_numpy(dtype=float) if auto else np.empty(0)
        used = used[np.isfinite(used)]
        values[key] = float(np.median(used)) if used.size else written
        texts.append(f"{written} ({_text(values[key])} used)" if used.size else
                     "unknown (no scene.toml of a base case, no base scene in study.json)" if written is None
                     else _text(written))
    return values, ", ".join(texts)


def rank(key: str, value):
    """How accurate `value` of `key` is, larger more (DIRECTIONS); None where it cannot be ranked."""
    way = DIRECTIONS.get(key)
    if way is None or value is None:
        return None
    if isinstance(way, tuple):
        return way.index(value) if value in way else None
    try:
        x = float(np.prod(value)) if isinstance(value, list) else float(value)
    except (TypeError, ValueError):
        return None
    return x if way == "larger" else -x


@dataclass
class Knob:
    """One knob: its scene keys, its settings (name -> {key: value}, the base first), those as text,
    and the most accurate one (None, with `why`, where it cannot be ranked)."""

    keys: tuple[str, ...]
    settings: dict[str, dict] = field(default_factory=dict)
    text: dict[str, str] = field(default_factory=dict)
    best: str | None = None
    why: str = ""

    @property
    def label(self) -> str:
        return ", ".join(self.keys)


def knobs_of(studies: list[StudyData]) -> list[Knob]:
    """The knobs of the studies, in the order their variants first appear; a setting's values come
    from the first study that has it."""
    knobs: dict[tuple, Knob] = {}
    for study in studies:
        for name, overrides in study.variants.items():
            keys = tuple(sorted(overrides))
            knob = knobs.setdefault(keys, Knob(keys))
            for member in (BASE, name):
                if member not in knob.settings:
                    knob.settings[member], knob.text[member] = setting(study, member, keys)
    for knob in knobs.values():
        ranks = {name: tuple(rank(k, v[k]) for k in knob.keys) for name, v in knob.settings.items()}
        unknown = sorted({k for k in knob.keys if k not in DIRECTIONS})
        if unknown:
            knob.why = f"no direction for {', '.join(unknown)}: add it to DIRECTIONS in analysis/accuracy.py"
        elif any(None in r for r in ranks.values()):
            knob.why = "a value that cannot be ranked: " + ", ".join(
                f"{n} = {knob.text[n]}" for n, r in ranks.items() if None in r)
        else:
            top = max(ranks.values())
            first = [n for n, r in ranks.items() if r == top]
            if len(first) > 1:
                knob.why = f"{' and '.join(first)} are equally accurate"
            else:
                knob.best = first[0]
    return list(knobs.values())


def cost_pairs(costs: pd.DataFrame, setting: str, reference: str) -> pd.DataFrame:
    """The ok cases of S and R at the same swept values: step_time_s (S's), step_time_s_ref, condition."""
    return costs[costs["variant"] == setting].merge(
        costs[costs["variant"] == reference], on=["match", "condition"], suffixes=("", "_ref"))


def _z(change, se) -> np.ndarray:
    """|change| / se, 0 where the change is exactly 0 (equal values, whatever their error)."""
    change, se = np.asarray(change, dtype=float), np.asarray(se, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(change == 0, 0.0, np.abs(change) / se)


def compare(study: StudyData, setting: str, reference: str, knob: str) -> tuple[list[dict], pd.DataFrame]:
    """The rows of `setting` against `reference` in one study (one per output and condition, the
    module docstring's sums), and the matched cases behind them."""
    v = study.usable
    pairs = v[v["variant"] == setting].merge(
        v[v["variant"] == reference], on=["match", "condition", "output"], suffixes=("", "_ref"))
    pairs = pairs.assign(change=pairs["value"] - pairs["value_ref"],
                         change_se=np.hypot(pairs["se"], pairs["se_ref"]))
    spent = cost_pairs(study.costs, setting, reference).groupby("condition")
    spent = spent.agg(time=("step_time_s", "sum"), time_ref=("step_time_s_ref", "sum"), n=("match", "size"))
    rows = []
    for (output, condition), g in pairs.groupby(["output", "condition"], sort=False):
        n = len(g)
        s, r = g["value"].mean(), g["value_ref"].mean()
        se_s, se_r = math.sqrt((g["se"] ** 2).sum()) / n, math.sqrt((g["se_ref"] ** 2).sum()) / n
        se = math.hypot(se_s, se_r)
        cost = spent.loc[condition] if condition in spent.index else {"time": 0.0, "time_ref": 0.0, "n": 0}
        rows.append({
            "study": study.name, "knob": knob, "setting": setting, "reference": reference,
            "output": output, "unit": OUTPUTS[output][1], "condition": condition, "cases": n,
            "mean": s, "mean_se": se_s, "reference_mean": r, "reference_mean_se": se_r,
            "change": s - r, "change_se": se,
            "rel_change": s / r - 1 if r != 0 else math.nan,  # d(S / R) = dS / R - S dR / R^2
            "rel_change_se": math.hypot(se_s / r, s * se_r / r**2) if r != 0 else math.nan,
            "z_max": float(np.max(_z(g["change"], g["change_se"]))),
            "within_noise": bool(abs(s - r) <= NOISE_SIGMAS * se),
            "cost_ratio": cost["time"] / cost["time_ref"] if cost["time_ref"] > 0 else math.nan,
            "cost_cases": int(cost["n"]),
        })
    cases = pairs.assign(study=study.name, setting=setting, reference=reference)
    return rows, cases[["study", "setting", "reference", "output", "condition", "match", "value", "se",
                        "value_ref", "se_ref", "change", "change_se"]]


def accuracy_table(studies: list[StudyData], knobs: list[Knob]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Every variant against the base, and every other setting of a knob against its most accurate
    one where that is not the base: (the rows, sorted by output, condition and knob; the cases)."""
    by_keys = {k.keys: k for k in knobs}
    rows, cases = [], []
    for study in studies:
        pairs = [(name, BASE, by_keys[tuple(sorted(o))]) for name, o in study.variants.items()]
        for knob in knobs:
            if knob.best not in (None, BASE) and knob.best in study.variants:
                pairs += [(name, knob.best, knob) for name in knob.settings
                          if name != knob.best and (name == BASE or name in study.variants)]
        for setting, reference, knob in pairs:
            r, c = compare(study, setting, reference, knob.label)
            rows += r
            cases.append(c)
    table = pd.DataFrame(rows, columns=COLUMNS)
    table = table.assign(_against=table["reference"] != BASE,
                         _output=table["output"].map(list(OUTPUTS).index))
    table = table.sort_values(["_against", "_output", "condition", "knob", "setting", "study"], kind="stable")
    cases = pd.concat(cases, ignore_index=True) if cases else pd.DataFrame()
    return table.drop(columns=["_against", "_output"]).reset_index(drop=True), cases


COLUMNS = ["study", "knob", "setting", "reference", "output", "unit", "condition", "cases", "mean",
           "mean_se", "reference_mean", "reference_mean_se", "change", "change_se", "rel_change",
           "rel_change_se", "z_max", "within_noise", "cost_ratio", "cost_cases"]


def setting_cost(studies: list[StudyData], name: str) -> float:
    """A setting's step time over the base's, pooled over the matched ok cases of every study."""
    if name == BASE:
        return 1.0
    pairs = [cost_pairs(s.costs, name, BASE) for s in studies]
    total, total_ref = (sum(p[c].sum() for p in pairs) for c in ("step_time_s", "step_time_s_ref"))
    return float(total / total_ref) if total_ref > 0 else math.nan


def recommend(table: pd.DataFrame, knobs: list[Knob], studies: list[StudyData]) -> list[dict]:
    """Per knob: its most accurate setting, each setting's cost and whether all its changes against
    that setting are within noise, and the chosen one (the cheapest within noise)."""
    out = []
    for knob in knobs:
        entry = {"knob": knob.label, "best": knob.best, "chosen": None, "why": knob.why, "settings": []}
        if knob.best is not None:
            for name in knob.settings:
                rows = table[(table["setting"] == name) & (table["reference"] == knob.best)]
                entry["settings"].append({
                    "setting": name, "values": knob.text[name], "cost": setting_cost(studies, name),
                    "comparisons": len(rows),
                    "z": float(_z(rows["change"], rows["change_se"]).max()) if len(rows) else math.nan,
                    "within_noise": name == knob.best or (len(rows) > 0 and bool(rows["within_noise"].all())),
                })
            fine = [s for s in entry["settings"] if s["within_noise"] and math.isfinite(s["cost"])]
            entry["chosen"] = min(fine, key=lambda s: s["cost"])["setting"] if fine else None
            if entry["chosen"] is None:
                entry["why"] = "no setting with a measured cost is within noise of the most accurate"
        out.append(entry)
    return out


RULE = (
    f"Rule: for each knob (the scene keys a variant changes; the base is a setting of every knob), the "
    "most accurate setting is the one furthest in the direction the key's accuracy grows (stiffer, "
    "smaller dt_safety, more gas cells, fewer DEM steps per gas step, SIMPLE before PISO: DIRECTIONS in "
    "fluidsweep/analysis/accuracy.py). The recommended setting is the cheapest one (timed-loop wall time "
    "over the base's, pooled over the matched cases) whose every change against the most accurate "
    f"setting, each output dry and wet in each study, is within noise (|change| <= {NOISE_SIGMAS:g} SE). "
    "Each knob is judged alone: what several cheaper settings change together was not measured."
)


def recommendation_text(recommendations: list[dict]) -> str:
    lines = [RULE, ""]
    for rec in recommendations:
        if rec["chosen"] is None:
            lines.append(f"- {rec['knob']}: no recommendation ({rec['why']}).")
            continue
        shown = {s["setting"]: s for s in rec["settings"]}
        chosen, best = shown[rec["chosen"]], shown[rec["best"]]
        others = "; ".join(
            f"{s['setting']} ({s['values']}): cost {s['cost']:.3g}, "
            + ("the most accurate" if s["setting"] == rec["best"] else
               f"{'within' if s['within_noise'] else 'not within'} noise over {s['comparisons']} "
               f"comparisons (largest |change| / SE {s['z']:.2g})")
            for s in rec["settings"])
        lines.append(
            f"- **{rec['knob']}: {rec['chosen']} ({chosen['values']})**, cost {chosen['cost']:.3g} of the "
            f"base's, against the most accurate {rec['best']} ({best['values']}, cost {best['cost']:.3g}). "
            f"Settings: {others}."
        )
    return "\n".join(lines)


SHOWN = {"study": "study", "knob": "knob", "setting": "setting", "reference": "against", "output": "output",
         "condition": "", "cases": "cases", "reference_mean": "reference", "change": "change",
         "change_se": "± SE", "rel_change_pct": "change %", "rel_change_se_pct": "± %", "z_max": "z_max",
         "within_noise": "within noise", "cost_ratio": "cost ratio"}


def _shown(rows: pd.DataFrame) -> pd.DataFrame:
    frame = rows.assign(rel_change_pct=100 * rows["rel_change"],
                        rel_change_se_pct=100 * rows["rel_change_se"],
                        output=rows["output"] + " [" + rows["unit"] + "]")
    return frame[list(SHOWN)].rename(columns=SHOWN).rename(columns={"": "dry/wet"})


def accuracy_markdown(studies, knobs, table, recommendations, notes, figure) -> str:
    text = [
        "# What accuracy costs, on the headline outputs",
        "",
        "Studies: " + ", ".join(f"{s.name} (`{s.root}`)" for s in studies) + ". Each variant against the "
        "base on the matched cases (the same swept values), dry and wet apart: the change of the mixing "
        "rate (mixing.parquet), u_mf (umf.parquet) and the mean and std of the pressure drop "
        f"(results.parquet, batch-means errors of each case's window, {BATCHES} batches), with its "
        "standard error, and its cost: the timed loop's wall time (step_time_s, JIT warm-up excluded) "
        f"over the reference's. Within noise: |change| <= {NOISE_SIGMAS:g} SE.",
        "",
        "Combined over the N matched cases: change = mean(setting) - mean(reference), each mean's SE "
        "sqrt(sum of the cases' SE^2) / N, the change's SE their quadrature sum (independent runs; the "
        "variants start from one bed, so where runs stay correlated this overstates it); change % = "
        "mean(setting) / mean(reference) - 1 with both SEs propagated; z_max the largest "
        "|change| / SE of one case (a large one under a small mean: cases changed in opposite "
        "directions); cost ratio = the setting's summed step times over the reference's. Every matched "
        "case is in accuracy_cases.csv.",
        "",
        "## Knobs",
        "",
        markdown_table(pd.DataFrame([
            {"knob": k.label, "settings": "; ".join(f"{n} = {t}" for n, t in k.text.items()),
             "most accurate": k.best or f"– ({k.why})"} for k in knobs])),
        "",
        "## Against the base",
        "",
        markdown_table(_shown(table[table["reference"] == BASE])),
        "",
    ]
    against = table[table["reference"] != BASE]
    if len(against):
        text += ["## Against the most accurate setting of each knob", "",
                 markdown_table(_shown(against)), ""]
    text += ["## Recommended settings", "", recommendation_text(recommendations), ""]
    text += [f"Figure skipped: {figure['skipped']}.", ""] if "skipped" in figure else [
        "Figure: `accuracy.png`, `accuracy.svg`: |change %| ± SE against the cost ratio (log axis), one "
        "panel per output, one marker per variant, filled dry and open wet.", ""]
    if notes:
        text += ["## Left out", ""] + [f"- {n}" for n in notes] + [""]
    return "\n".join(text)


def left_out(study: StudyData) -> list[str]:
    """Per output and variant, how many of the study's values did not enter, and why."""
    bad = study.values[study.values["reason"].notna()]
    lines = []
    for (output, variant), g in bad.groupby(["output", "variant"], sort=False):
        total = ((study.values["output"] == output) & (study.values["variant"] == variant)).sum()
        why = ", ".join(f"{r} {n}" for r, n in g["reason"].value_counts().items())
        lines.append(f"{study.name}: {output}, {variant}: {len(g)} of {total} left out ({why})")
    return lines


def write_accuracy(dirs, out) -> dict:
    """accuracy.csv/.parquet, accuracy_cases.csv, accuracy.md and accuracy.png/.svg into `out`.

    Returns {"table", "cases", "knobs", "recommendations", "figure", "notes"}.
    """
    from fluidsweep.analysis.figures.accuracy import accuracy_vs_cost

    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ReportError(f"--out {out}: a file, not a folder")
    studies = [load_study(d) for d in dirs]
    notes = [n for s in studies for n in s.notes] + [n for s in studies for n in left_out(s)]
    knobs = knobs_of(studies)
    table, cases = accuracy_table(studies, knobs)
    recommendations = recommend(table, knobs, studies)
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "accuracy.csv", index=False)
    write_parquet(out / "accuracy.parquet", table)
    cases.to_csv(out / "accuracy_cases.csv", index=False)
    try:
        figure = accuracy_vs_cost(table[table["reference"] == BASE], out / "accuracy",
                                  {name: label for name, (label, _) in OUTPUTS.items()})
    except MissingData as exc:
        figure = {"skipped": str(exc)}
    write_text(out / "accuracy.md", accuracy_markdown(studies, knobs, table, recommendations, notes, figure))
    return {"table": table, "cases": cases, "knobs": knobs, "recommendations": recommendations,
            "figure": figure, "notes": notes}
