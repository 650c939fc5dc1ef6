"""The `fluidsweep` command.

Exit codes: 0 success, 1 a run that failed (unphysical state; see its summary.json), 2 bad input
(scene, options), with the message on stderr and no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

from fluidsweep.scene import Scene, SceneError, builtin_scenes, parse_override

# `fluidsweep bench WHAT`: module fluidsweep.bench.<module> with add_arguments(p) and main(args)
BENCHES = {
    "contact-detection": (
        "contact_detection",
        "time per neighbour search against N (thesis Fig 3.3)",
    ),
    "dem": ("dem", "particle-steps per second of dry Hertz-Mindlin beds, beside LIGGGHTS"),
    "effects": ("effects", "cost of a DEM step dry, with the bridge code off, wet, with rolling resistance, "
                "with a conserved liquid, with wall bridges, with unequal radii"),
    "coupled": ("coupled", "wall time per simulated second with the gas (SIMPLE, PISO) against DEM alone"),
    "scaling": ("scaling", "strong scaling of a fluidised bed on 1 and 2 MPI ranks; bytes per step"),
}
# `fluidsweep verify WHAT`: module fluidsweep.verify.<module>, the same interface. `fluidsweep bench
# WHAT` with these names is the old spelling, kept as an alias.
VERIFIES = {
    "accuracy": ("accuracy", "error against wall time for dt_safety and stiffness_scale"),
    "cohesion": ("cohesion", "a released column dry and wet against the granular Bond number (Fig 4.1)"),
    "gas": ("gas", "pressure-drop change and cost of the gas grid, substeps and SIMPLE tolerance"),
    "wet-collision": ("wet_collision", "critical speed of a bridged head-on pair beside the energy balance"),
    "stability": ("stability", "stability atlas: each hard knob walked to the first failing setting"),
}


def _overrides(pairs: list[str]) -> dict:
    return dict(parse_override(p) for p in pairs or [])


def _cmd_run(args) -> int:
    """One run; under mpiexec every rank runs this, and only rank 0 prints."""
    from fluidsweep.parallel.comm import fail_all, world

    comm = world()
    try:
        return _run_on(args, comm)
    except SceneError as exc:  # every rank reads the same scene, so all of them stop here together
        if comm.root:
            print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # possibly on this rank alone: stop the others too
        fail_all(comm, exc)
        raise


def _run_on(args, comm) -> int:
    from fluidsweep.engine import RunFailed, run

    if args.resume:
        out = Path(args.resume)
        if args.scene or args.set:
            raise SceneError(
                "--resume DIR continues the run in DIR as it was; give no SCENE or --set"
            )
    else:
        if not args.scene:
            raise SceneError("give a SCENE (a file or one of: " + ", ".join(builtin_scenes()) + ")")
        scene = Scene.from_toml(args.scene, _overrides(args.set))
        out = Path(args.out) if args.out else Path("runs") / scene.name
    try:
        result = run(
            None if args.resume else scene, out, resume=bool(args.resume), quiet=args.quiet,
            comm=comm, until=args.until,
        )
    except RunFailed as exc:  # raised on every rank together
        if comm.root:
            print(f"error: run failed: {exc}\n  (details in {out / 'summary.json'})", file=sys.stderr)
        return 1
    s = result.summary
    if not comm.root:
        return 0
    if s["status"] == "stopped":
        print(f"stopped at t = {s['simulated_time_s']:.4g} s; continue with: fluidsweep run --resume {out}")
        return 0
    if not args.quiet:
        rate = s.get("particle_steps_per_s")
        print(
            f"{s['scene_name']}: {s['steps']} steps of {s['dem_dt']:.3g} s, "
            f"{s['simulated_time_s']:.4g} s simulated in {s['wall_time_s']:.1f} s"
            + (f" ({rate / 1e6:.2f} M particle-steps/s)" if rate else "")
        )
    print(f"results in {result.path}")
    return 0


def _cmd_tool(args) -> int:
    """`fluidsweep bench|verify WHAT OPTIONS`: the module's own parser reads OPTIONS."""
    package, (module, text) = ("bench", BENCHES[args.what]) if args.what in BENCHES else (
        "verify", VERIFIES[args.what])
    mod = importlib.import_module(f"fluidsweep.{package}.{module}")
    parser = argparse.ArgumentParser(prog=f"fluidsweep {args.command} {args.what}", description=text)
    mod.add_arguments(parser)
    return mod.main(parser.parse_args(args.options))


def _cmd_report(args) -> int:
    from fluidsweep.analysis.report import write_report
    from fluidsweep.errors import ReportError

    try:
        drawn = write_report(args.dir, args.out, args.velocity, args.surface_tension, args.start_up)
    except ReportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    made = [name for name, data in drawn.items() if "skipped" not in data]
    print(f"report in {args.out}: {len(made)} of {len(drawn)} figures, summary.md")
    for name, data in drawn.items():
        if "skipped" in data:
            print(f"  skipped {name}: {data['skipped']}")
    return 0


def _cmd_accuracy(args) -> int:
    from fluidsweep.analysis.accuracy import write_accuracy
    from fluidsweep.errors import ReportError

    try:
        done = write_accuracy(args.dirs, args.out)
    except ReportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    table = done["table"]
    print(f"accuracy of {table['setting'].nunique()} settings in {len(args.dirs)} studies: "
          f"{args.out}/accuracy.md, accuracy.csv, accuracy.parquet, accuracy_cases.csv"
          + ("" if "skipped" in done["figure"] else ", accuracy.png, accuracy.svg"))
    for rec in done["recommendations"]:
        print(f"  {rec['knob']}: " + (rec["chosen"] or f"no recommendation ({rec['why']})"))
    for note in done["notes"] + ([f"figure skipped: {done['figure']['skipped']}"]
                                 if "skipped" in done["figure"] else []):
        print(f"  note: {note}")
    return 0


def _cmd_numbers(args) -> int:
    import json

    from fluidsweep.numbers import characterise, format_table

    result = characterise(
        args.radius,
        args.density,
        args.surface_tension,
        args.velocity,
        args.voidage,
        gas_density=args.gas_density,
        gas_viscosity=args.gas_viscosity,
        bed_height=args.bed_height,
        gravity=args.gravity,
    )
    print(json.dumps(result, indent=2) if args.json else format_table(result))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fluidsweep", description="CFD-DEM of wet and dry gas-fluidised beds."
    )
    from fluidsweep import __version__

    parser.add_argument("--version", action="version", version=f"fluidsweep {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser(
        "run",
        help="run one simulation",
        description="Run one simulation and write its run directory.",
    )
    p.add_argument(
        "scene", nargs="?", help=f"a scene file, or a built-in scene: {', '.join(builtin_scenes())}"
    )
    p.add_argument("--out", help="run directory (default: runs/NAME)")
    p.add_argument(
        "--set",
        action="append",
        metavar="TABLE.KEY=VALUE",
        help="override a scene key (repeatable), e.g. --set run.duration=0.5",
    )
    p.add_argument("--resume", metavar="DIR", help="continue the run in DIR from its checkpoint")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.add_argument("--until", type=float, metavar="TIME",
                   help="stop at the first output at or after TIME simulated seconds, keeping the "
                        "checkpoint (status \"stopped\"); go on later with --resume")
    p.set_defaults(func=_cmd_run)

    from fluidsweep import numbers

    n = sub.add_parser(
        "numbers",
        help="characterisation numbers of one case",
        description="Bo_g, Co, Ca_g (eqs 4-4, 4-6, 4-8), the cohesion verdict and u_mf "
        "(Wen & Yu, Ergun) for one case (PHYSICS.md section 9). SI units.",
    )
    n.add_argument("--radius", type=float, required=True, help="particle radius R [m]")
    n.add_argument("--density", type=float, required=True, help="particle density rho_s [kg/m3]")
    n.add_argument("--surface-tension", type=float, required=True, help="gamma [N/m]; 0 is dry")
    n.add_argument("--velocity", type=float, required=True, help="slip velocity u - v_p, taken as U [m/s]")
    n.add_argument(
        "--voidage", type=float, default=numbers.DEFAULT_VOIDAGE, help="eps (default 0.4; PHYSICS.md 9)"
    )
    n.add_argument("--gas-density", type=float, default=numbers.GAS_DENSITY, help="rho_g (default 1.23)")
    n.add_argument(
        "--gas-viscosity", type=float, default=numbers.GAS_VISCOSITY, help="mu_g (default 1.8e-5)"
    )
    n.add_argument(
        "--bed-height",
        type=float,
        default=numbers.THESIS_BED_HEIGHT,
        help=f"bed height delta for Co [m] (default {numbers.THESIS_BED_HEIGHT:.4g}: the thesis bed, "
        "2000 spheres of R = 0.5 mm in 30 mm x 1 mm at eps 0.4)",
    )
    n.add_argument("--gravity", type=float, default=numbers.GRAVITY, help="g (default 9.81)")
    n.add_argument("--json", action="store_true", help="print one JSON object")
    n.set_defaults(func=_cmd_numbers)

    aliases = ", ".join(sorted(VERIFIES))
    b = sub.add_parser(
        "bench",
        help="throughput benchmarks",
        description="Throughput benchmarks, each printing ratios measured in one run (JIT warm-up "
        "excluded). " + "; ".join(f"{k}: {v[1]}" for k, v in BENCHES.items())
        + f". Aliases of `fluidsweep verify WHAT` (the old spelling): {aliases}.",
    )
    b.add_argument("what", choices=[*sorted(BENCHES), *sorted(VERIFIES)],
                   help=f"which benchmark ({aliases}: aliases of `fluidsweep verify WHAT`)")
    b.add_argument("options", nargs=argparse.REMAINDER, help="its options (fluidsweep bench WHAT -h)")
    b.set_defaults(func=_cmd_tool)
    ver = sub.add_parser(
        "verify",
        help="verification studies",
        description="Verification studies, each measuring an error against a reference and what it "
        "costs. " + "; ".join(f"{k}: {v[1]}" for k, v in VERIFIES.items()) + ".",
    )
    ver.add_argument("what", choices=sorted(VERIFIES), help="which study")
    ver.add_argument("options", nargs=argparse.REMAINDER, help="its options (fluidsweep verify WHAT -h)")
    ver.set_defaults(func=_cmd_tool)
    from fluidsweep.sweep.cli import add_regime_map_parser, add_sweep_parser

    add_sweep_parser(sub)
    add_regime_map_parser(sub)
    add_report_parser(sub)
    add_accuracy_parser(sub)
    return parser


def add_report_parser(subparsers) -> None:
    """`fluidsweep report DIR --out FOLDER` (fluidsweep.analysis.report)."""
    p = subparsers.add_parser(
        "report",
        help="the thesis' figures 4.3 to 4.9 from a study",
        description="From a study directory (its results.parquet, timeseries.parquet and the cases' "
        "snapshots.h5), draw the thesis' figures 4.3 to 4.9 as PNG and SVG into FOLDER with summary.md, "
        "the tables behind them. A figure the study has no data for is skipped with a note.",
    )
    p.add_argument("dir", metavar="DIR", help="the study directory (fluidsweep sweep --out DIR)")
    p.add_argument("--out", required=True, metavar="FOLDER", help="folder for the figures and summary.md")
    p.add_argument(
        "--velocity",
        type=float,
        metavar="U",
        help="U [m/s] of figs 4.3 and 4.5 (default: the most surface tensions)",
    )
    p.add_argument(
        "--surface-tension",
        type=float,
        metavar="GAMMA",
        help="gamma [N/m] of figs 4.4 and 4.7 (default: dry)",
    )
    p.add_argument(
        "--start-up",
        type=float,
        metavar="S",
        help="u_mf from the pressure drop from t_gas + S on [s] (default: the cases' gas.startup_time; "
        "results.parquet's mean and std keep the run's own window)",
    )
    p.set_defaults(func=_cmd_report)


def add_accuracy_parser(subparsers) -> None:
    """`fluidsweep accuracy DIR [DIR ...] --out FOLDER` (fluidsweep.analysis.accuracy)."""
    p = subparsers.add_parser(
        "accuracy",
        help="what each variant of a study changes in the headline outputs, against its cost",
        description="From study directories with [variants]: each variant's change of the mixing rate, "
        "u_mf and the mean and std of the pressure drop against the base (and against its knob's most "
        "accurate setting), dry and wet, with standard errors, against the wall time; writes "
        "accuracy.csv/.parquet, accuracy_cases.csv, accuracy.md (with the recommended settings) and "
        "accuracy.png/.svg into FOLDER. An output the studies have no table for is skipped with a note.",
    )
    p.add_argument("dirs", nargs="+", metavar="DIR", help="study directories (fluidsweep sweep --out DIR)")
    p.add_argument("--out", required=True, metavar="FOLDER", help="folder for the tables and the figure")
    p.set_defaults(func=_cmd_accuracy)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except SceneError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
