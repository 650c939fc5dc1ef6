"""Adaptive regime mapping (`[sweep] mode = "adaptive"`): bisect the cohesive transition in log gamma.

A line is one combination of the swept keys other than `refine` (e.g. one gas velocity). On each
line the dry case (refine = 0) and the listed starting values run first. A case counts as cohesive
when its `metric` (default: the mixing rate) relative to the dry case of its line is below
`threshold`. With lo the largest non-cohesive value below hi, the smallest cohesive one, the line
bisects in log scale, next = sqrt(lo hi), one case at a time, each submitted as soon as the previous
result of its line arrives (lines run side by side), until hi / lo - 1 <= tolerance. At fixed
velocity and eps, Ca_g (eq 4-8) is proportional to gamma, so the bracket on gamma is the bracket on
Ca_g with the same ratio. Every line's bracket, in the refined value and in Ca_g, is in
`DIR/transitions.parquet` (`derived.measured_transition`, rewritten after every case).
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

from fluidsweep.analysis.derived import first_cohesive_bracket
from fluidsweep.sweep import cases as cs
from fluidsweep.sweep.study import Case, Study
from fluidsweep.sweep.studyrun import Runner, StudyRun

BRACKETED = "bracketed"


class Line:
    """One line's state: values run so far (value -> metric, None if failed or not finite)."""

    def __init__(self, params: dict, starts: list[float], opts: dict):
        self.params, self.opts = params, opts
        self.waiting = {0.0, *starts}
        self.metric: dict[float, float | None] = {}
        self.cases: dict[float, Case] = {}
        self.refinements = 0
        self.status, self.message = "running", ""

    def cohesive(self, value: float) -> bool:
        return self.metric[value] / self.metric[0.0] < self.opts["threshold"]

    def bracket(self) -> tuple[float | None, float | None]:
        """(lo, hi): the first cohesive value and the largest non-cohesive one below it."""
        positive = [v for v in self.metric if v > 0]
        return first_cohesive_bracket(positive, [self.cohesive(v) for v in positive])

    def next_value(self) -> float | None:
        """The next value to run, or None when the line is finished (status and message then set)."""
        if self.waiting:
            return None
        bad = [v for v, m in self.metric.items() if m is None]
        if bad:
            return self._finish("failed", f"no usable {self.opts['metric']} at {self.key} = {bad[0]:g}")
        if not self.metric[0.0] > 0:
            return self._finish("failed", f"dry {self.opts['metric']} = {self.metric[0.0]!r} is not positive")
        lo, hi = self.bracket()
        if hi is None:
            return self._finish("not_bracketed", f"no cohesive case up to {self.key} = {max(self.metric):g}")
        if lo is None:
            return self._finish("not_bracketed", f"cohesive already at the lowest {self.key} = {hi:g}")
        if hi / lo - 1.0 <= self.opts["tolerance"]:
            return self._finish(BRACKETED, f"transition between {lo:.6g} and {hi:.6g}")
        if self.refinements >= self.opts["max_refinements"]:
            return self._finish("max_refinements", f"stopped at [{lo:.6g}, {hi:.6g}]")
        self.refinements += 1
        return math.sqrt(lo * hi)

    @property
    def key(self) -> str:
        return self.opts["refine"]

    def _finish(self, status: str, message: str) -> None:
        self.status, self.message = status, message
        return None

    def outcome(self) -> dict:
        """The line's result: its params, status, message and bracket (transitions.parquet has its Ca_g)."""
        lo, hi = self.bracket() if self.status != "failed" else (None, None)
        row = {**self.params, "status": self.status, "message": self.message, "refine": self.key}
        row |= {"lo": lo, "hi": hi, "transition": math.sqrt(lo * hi) if lo and hi else None}
        row["cases"], row["refinements"] = len(self.metric), self.refinements
        return row


def run_adaptive(
    study: Study, out: str | Path, client, runner: Runner = cs.run_subprocess, retries=None, stream=None
):
    """Run the adaptive study; the report's `extra["transitions"]` holds each line's outcome."""
    opts = study.options["sweep"]
    refine = opts["refine"]
    others = [k for k in study.sweep if k != refine]
    starts = sorted({float(v) for v in study.sweep[refine] if v > 0})
    run = StudyRun(study, out, client, runner, retries, stream)
    lines, where = [], {}

    def submit(line: Line, value: float) -> None:
        case = study.case({**line.params, refine: value})
        line.cases[value] = case
        where[case.case_id] = (line, value)
        line.waiting.add(value)
        run.add(case)

    variants = [{"variant": name} for name in study.variant_names()] or [{}]
    for variant, combo in itertools.product(variants, itertools.product(*(study.sweep[k] for k in others))):
        line = Line(variant | dict(zip(others, combo, strict=True)), starts, opts)
        lines.append(line)
        for value in sorted(line.waiting):
            submit(line, value)
    run.write()
    for case, record in run.completed():
        line, value = where[case.case_id]
        line.waiting.discard(value)
        metric = (record.get("summary") or {}).get(opts["metric"]) if record["status"] == cs.OK else None
        usable = isinstance(metric, int | float) and not isinstance(metric, bool) and math.isfinite(metric)
        line.metric[value] = float(metric) if usable else None
        following = line.next_value()
        if following is not None:
            submit(line, following)
    run.progress.close()
    run.report.extra["transitions"] = [line.outcome() for line in lines]
    return run.report
