"""The accuracy study's figure (`fluidsweep accuracy`): each variant's relative change of each headline
output against the base, with its standard error, against the variant's cost."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd

from fluidsweep.analysis.figures.common import artist_data, axis_labels, new_figure, save
from fluidsweep.errors import MissingData

MARKERS = "osD^vP*Xhp<>"


def accuracy_vs_cost(table: pd.DataFrame, stem, labels: dict[str, str] | None = None) -> dict:
    """|relative change| in % (± its standard error) against the cost ratio (log x), one panel per
    output (in the table's order), one marker and colour per variant, filled dry and open wet.

    `table`: rows of analysis.accuracy.accuracy_table against one reference; `labels`: output ->
    its name in words. Rows without a finite cost ratio or relative change are not drawn (log axis;
    no reference mean)."""
    import matplotlib
    from matplotlib.lines import Line2D
    from matplotlib.ticker import FormatStrFormatter, LogLocator, NullFormatter

    drawn = table[np.isfinite(table["cost_ratio"].to_numpy(dtype=float))
                  & np.isfinite(table["rel_change"].to_numpy(dtype=float))
                  & (table["cost_ratio"].to_numpy(dtype=float) > 0)]
    if drawn.empty:
        raise MissingData("no variant with both a relative change and a cost ratio")
    outputs = list(dict.fromkeys(drawn["output"]))
    variants = list(dict.fromkeys(drawn["setting"]))
    colours = matplotlib.colormaps["tab10"](np.arange(len(variants)) % 10)
    style = {v: (MARKERS[i % len(MARKERS)], tuple(colours[i])) for i, v in enumerate(variants)}
    columns = min(2, len(outputs))
    fig = new_figure(5.0 * columns, 3.8 * math.ceil(len(outputs) / columns))
    axes = fig.subplots(math.ceil(len(outputs) / columns), columns, squeeze=False).ravel()
    panels = []
    for ax, output in zip(axes, outputs, strict=False):
        rows = drawn[drawn["output"] == output]
        points = []
        for row in rows.itertuples(index=False):
            marker, colour = style[row.setting]
            bars = ax.errorbar([row.cost_ratio], [100 * abs(row.rel_change)], yerr=[100 * row.rel_change_se],
                               marker=marker, ms=6, capsize=3, ls="none", color=colour,
                               mfc=colour if row.condition == "dry" else "none")
            points.append({"study": row.study, "setting": row.setting, "condition": row.condition,
                           "cost_ratio": float(artist_data(bars.lines[0], "x")[0]),
                           "rel_change_pct": float(artist_data(bars.lines[0], "y")[0])})
        ax.axvline(1.0, color="0.5", lw=0.8, ls=":")
        ax.set_xscale("log")
        ax.margins(x=0.15)
        ax.xaxis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
        ax.xaxis.set_major_formatter(FormatStrFormatter("%g"))
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_ylim(bottom=0.0)
        label = (labels or {}).get(output, output)
        ax.set_xlabel("cost: timed-loop wall time over the reference's [–]")
        ax.set_ylabel(f"|change of {label}| [%]")
        ax.set_title(f"{label} ({output}, {rows['unit'].iloc[0]})")
        panels.append({"output": output, "points": points, **axis_labels(ax)})
    for ax in axes[len(outputs):]:
        ax.set_visible(False)
    handles = [Line2D([], [], marker=m, color=c, ls="none", label=v) for v, (m, c) in style.items()]
    handles += [Line2D([], [], marker="o", color="k", ls="none", label="dry"),
                Line2D([], [], marker="o", color="k", mfc="none", ls="none", label="wet")]
    axes[0].legend(handles=handles, fontsize="small")
    fig.suptitle("What each variant changes against the base, and what it costs")
    return {"panels": panels, "files": save(fig, stem)}
