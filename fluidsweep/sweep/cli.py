"""`fluidsweep sweep` and `fluidsweep regime-map`: registered on the main parser by fluidsweep/cli.py.

Each subcommand's func returns an exit code: 0 done, 1 a study with failed cases (recorded in
results.parquet), and input errors raise StudyError (a SceneError: the main command exits 2).
"""

from __future__ import annotations

import sys
from contextlib import contextmanager
from pathlib import Path

from fluidsweep.sweep import study as st
from fluidsweep.sweep.study import Study, StudyError

SLURM_FLAGS = ("queue", "walltime", "cores", "memory", "jobs", "account")


def add_sweep_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "sweep",
        help="run a study (every case not yet done) on Dask",
        description="Expand a study file into cases and run those not complete in DIR on a Dask "
        "cluster: a local one (default), an existing scheduler, or SLURM jobs. Writes "
        "DIR/results.parquet and DIR/timeseries.parquet after every case.",
    )
    p.add_argument("study", help="the study file (TOML)")
    p.add_argument("--out", help="study directory (default: runs/NAME)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, help="local worker processes (default: cores / ranks_per_case)")
    where.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask scheduler: tcp://host:port, or a scheduler file",
    )
    where.add_argument(
        "--slurm", action="store_true", help="submit Dask workers as SLURM jobs (dask-jobqueue)"
    )
    g = p.add_argument_group("SLURM", "override the study's [slurm] table (for --slurm and --write-jobs)")
    g.add_argument("--queue", help="partition")
    g.add_argument("--walltime", help="job time limit, HH:MM:SS")
    g.add_argument("--cores", type=int, help="cores per job")
    g.add_argument("--memory", help="memory per job, e.g. 8GB")
    g.add_argument("--jobs", type=int, help="worker jobs (--slurm) or nodes (sweep.sbatch)")
    g.add_argument("--account", help="account to charge")
    p.add_argument("--retries", type=int, help="reruns of a failed case (default: [execution] retries)")
    p.add_argument("--dashboard", action="store_true", help="serve the Dask dashboard on 127.0.0.1")
    p.add_argument(
        "--write-jobs",
        metavar="FOLDER",
        help="write run.sbatch and sweep.sbatch for this study there, and exit",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=_cmd_sweep)


def add_regime_map_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "regime-map",
        help="the Ca_g regime map of a study",
        description="Ca_g (log) against U / u_mf,dry for every wet case, coloured by mixing rate "
        "relative to dry, marked by the cohesive verdict, with Ca_g = 1 and the measured transition.",
    )
    p.add_argument("results", help="a study's results.parquet")
    p.add_argument("--out", required=True, help="image file (.png, .svg, .pdf)")
    p.add_argument("--umf-dry", type=float, help="u_mf of the dry bed, m/s (default: Wen & Yu)")
    p.add_argument(
        "--threshold",
        type=float,
        default=0.5,
        help="cohesive when mixing rate / dry is below this (default 0.5)",
    )
    p.add_argument(
        "--metric",
        choices=["mixing_rate_per_s", "mixing_progress"],
        default="mixing_rate_per_s",
        help="what is compared with dry: the fitted mixing rate (default), or the mixing progress "
        "(I_0 - I_end) / (I_0 - I_random), defined even for runs too short to fit a rate",
    )
    p.set_defaults(func=_cmd_regime_map)


def _apply_slurm_flags(study: Study, args) -> None:
    given = {k: getattr(args, k) for k in SLURM_FLAGS if getattr(args, k) is not None}
    current = {k: v for k, v in study.options["slurm"].items() if v is not None}
    try:
        study.options["slurm"] = st.check_options("slurm", current | given)
    except StudyError as exc:
        raise StudyError(f"SLURM options (the flags over the study's [slurm]): {exc}") from None


@contextmanager
def _client(study: Study, args):
    from distributed import Client

    from fluidsweep.sweep.execute import default_workers, local_client

    if args.scheduler:
        try:
            if Path(args.scheduler).is_file():
                client = Client(scheduler_file=args.scheduler, timeout="30s")
            else:
                client = Client(args.scheduler, timeout="30s")
        except OSError as exc:
            raise StudyError(f"--scheduler {args.scheduler}: cannot connect ({exc})") from None
        with client:
            yield client
    elif args.slurm:
        from fluidsweep.sweep.slurm import slurm_cluster

        with slurm_cluster(study, args.dashboard) as cluster, Client(cluster) as client:
            yield client
    else:
        workers = args.workers or default_workers(study.options["execution"]["ranks_per_case"])
        if workers < 1:
            raise StudyError(f"--workers {workers}: must be at least 1")
        with local_client(workers, args.dashboard) as client:
            yield client


def _cmd_sweep(args) -> int:
    from fluidsweep.io.files import write_text
    from fluidsweep.sweep.execute import run_study
    from fluidsweep.sweep.slurm import render_run_job, render_sweep_job

    study = Study.from_toml(args.study)
    _apply_slurm_flags(study, args)
    out = Path(args.out) if args.out else Path("runs") / study.name
    if args.retries is not None and args.retries < 0:
        raise StudyError(f"--retries {args.retries}: must be >= 0")
    if args.write_jobs:
        folder = Path(args.write_jobs)
        folder.mkdir(parents=True, exist_ok=True)
        write_text(folder / "run.sbatch", render_run_job(study))
        write_text(
            folder / "sweep.sbatch", render_sweep_job(study, str(Path(args.study).resolve()), str(out))
        )
        print(f"job scripts in {folder}: run.sbatch (one MPI simulation), sweep.sbatch (this study)")
        return 0
    with _client(study, args) as client:
        report = run_study(
            study, out, client, retries=args.retries, stream=None if args.quiet else sys.stderr
        )
    total = len(report.ran) + len(report.skipped)
    print(
        f"{study.name}: {total} cases: {len(report.ran)} run, {len(report.skipped)} already done, "
        f"{len(report.failed)} failed; results in {out / 'results.parquet'}"
    )
    for line in report.extra.get("transitions", []):
        print(f"  {line['status']}: {line['message']}")
    return 1 if report.failed else 0


def _cmd_regime_map(args) -> int:
    import pandas as pd

    from fluidsweep.sweep.regime import regime_map, transitions_beside

    path = Path(args.results)
    if not path.is_file():
        raise StudyError(f"{path}: no such results table; give a study's results.parquet")
    if not 0 < args.threshold < 1:
        raise StudyError(f"--threshold {args.threshold}: must lie in (0, 1)")
    try:
        drawn = regime_map(
            pd.read_parquet(path), args.out, args.umf_dry, transitions_beside(path), args.threshold,
            args.metric,
        )
    except (ValueError, KeyError) as exc:
        raise StudyError(f"{path}: {exc}") from None
    print(f"regime map in {args.out} (u_mf,dry = {drawn['u_mf_dry']:.4g} m/s, {drawn['u_mf_dry_source']})")
    return 0
