"""A study's five tables, rewritten atomically (each file whole, old or new) after every finished case.

- `results.parquet`: one row per case (`results.case_row`), its numbers on the measured dry bed
  where the study has one (`derived.dry_bed`), else on the study's `[numbers] voidage`;
- `timeseries.parquet`: every case's time series, long, with a `case_id` column;
- `umf.parquet`: one row per line of the swept keys other than the gas velocity (`derived.umf_lines`
  with `derived.umf_numbers`);
- `mixing.parquet`: one row per case (`derived.mixing_table`);
- `transitions.parquet`: one row per line of the swept keys other than the refined one
  (`derived.measured_transition`), bracketed from the grid or by the adaptive bisection.

Only finished cases (ok or failed) contribute numbers; a pending one is a row with its status, so a
killed study's tables say what its finished cases say. The aggregate tables hold no wall time or
attempt count, so rerunning a finished study rewrites them byte for byte.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import pandas as pd

from fluidsweep.analysis import derived
from fluidsweep.io.files import write_parquet
from fluidsweep.sweep.results import case_row, long_series, results_frame

TABLES = ("results", "timeseries", "umf", "mixing", "transitions")


def study_tables(cases: Mapping, records: Mapping[str, dict], series: Mapping, options: dict) -> dict:
    """The five tables of a study: {name: DataFrame}.

    `cases`: case id -> `study.Case`; `records`: case id -> its record (status, error, attempts,
    wall_time_s, log, case_dir and the run's `summary` or None); `series`: case id -> its time
    series or None; `options`: the study's options (`[numbers] voidage`, `[sweep]` metric,
    threshold, refine, mode, tolerance).
    """
    voidage = options["numbers"]["voidage"]
    sweep = options["sweep"]

    def rows(eps_of: Mapping[str, float]) -> pd.DataFrame:
        return results_frame(
            [
                case_row(
                    cid,
                    case.params,
                    case.scene,
                    records[cid],
                    records[cid].get("summary"),
                    eps_of.get(cid, voidage),
                )
                for cid, case in cases.items()
            ]
        )

    timeseries = long_series({cid: series.get(cid) for cid in cases})
    first = rows({})
    umf = derived.umf_lines(first, timeseries)
    bed = derived.dry_bed(first, umf)
    measured = bed.dropna(subset=["eps_dry_measured"])
    results = rows(dict(zip(measured["case_id"], measured["eps_dry_measured"], strict=True)))
    results = _with_bed(results, bed)
    return {
        "results": results,
        "timeseries": timeseries,
        "umf": derived.umf_numbers(umf, results),
        "mixing": derived.mixing_table(results, sweep["metric"], sweep["threshold"]),
        "transitions": derived.measured_transition(
            results, sweep["threshold"], sweep["metric"], sweep["refine"], sweep["mode"], sweep["tolerance"]
        ),
    }


def _with_bed(results: pd.DataFrame, bed: pd.DataFrame) -> pd.DataFrame:
    """results with the measured dry bed's columns and eps_source after the numbers."""
    frame = results.merge(bed, on="case_id", how="left")
    frame["eps_source"] = (
        frame["eps_dry_measured"].notna().map({True: derived.MEASURED, False: derived.STUDY_VOIDAGE})
    )
    added = [*bed.columns.drop("case_id"), "eps_source"]
    at = list(results.columns).index("cohesive_predicted") + 1
    order = [*results.columns[:at], *added, *results.columns[at:]]
    return frame[order]


def write_tables(out: str | Path, cases: Mapping, records: Mapping, series: Mapping, options: dict) -> None:
    """Compute `study_tables` and write each as DIR/NAME.parquet, atomically."""
    out = Path(out)
    for name, frame in study_tables(cases, records, series, options).items():
        write_parquet(out / f"{name}.parquet", frame)
