"""`fluidsweep sweep` and `fluidsweep regime-map`: registered on the main parser by fluidsweep/cli.py.

Each subcommand's func returns an exit code: 0 done, 1 a study with failed cases (recorded in
results.parquet), 3 the --slurm workers were lost, and input errors raise StudyError (a
SceneError: the main command exits 2).
"""

from __future__ import annotations

import sys
import threading
import time
from contextlib import ExitStack, contextmanager
from pathlib import Path

from fluidsweep.errors import ClusterLost, StudyError
from fluidsweep.sweep.site import Site, load_site, slurm_options
from fluidsweep.sweep.study import Study

SLURM_FLAGS = ("queue", "walltime", "cores", "memory", "jobs", "account")
WORKER_TIMEOUT_S = 60.0  # --slurm: no worker connected and no worker job queued, for this long: give up
POLL_S = 5.0
LOST = 3  # exit status when the --slurm workers are gone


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
    g.add_argument(
        "--worker-timeout",
        type=float,
        default=WORKER_TIMEOUT_S,
        metavar="S",
        help="--slurm: exit 3 when no worker has been connected and no worker job pending or "
        f"running for S seconds (default {WORKER_TIMEOUT_S:g})",
    )
    p.add_argument(
        "--site",
        metavar="FILE",
        help="site file: mpiexec, setup and SLURM defaults (default: $FLUIDSWEEP_SITE, "
        "else ~/.config/fluidsweep/site.toml)",
    )
    p.add_argument(
        "--trust-study-commands",
        action="store_true",
        help="run the mpiexec and setup commands the study file names (printed first)",
    )
    p.add_argument("--retries", type=int, help="reruns of a failed case (default: [execution] retries)")
    p.add_argument(
        "--dashboard",
        nargs="?",
        const="127.0.0.1:0",
        metavar="ADDRESS",
        help="serve the Dask dashboard (default address 127.0.0.1 on a free port)",
    )
    p.add_argument(
        "--shutdown-cluster",
        action="store_true",
        help="with --scheduler: shut the scheduler and its workers down at the end (sweep.sbatch)",
    )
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


def apply_site(study: Study, site: Site, args) -> None:
    """The commands and [slurm] options in force: the site file's, the study's, then the flags."""
    if study.commands["mpiexec"] or study.commands["setup"]:  # a study read with trust_commands
        from fluidsweep.sweep.slurm import TRUSTED

        study.commands = {
            "mpiexec": study.commands["mpiexec"] or site.mpiexec,
            "setup": study.commands["setup"] or site.setup,
            "source": TRUSTED,
        }
    else:
        study.commands = {"mpiexec": site.mpiexec, "setup": site.setup, "source": site.source}
    flags = {k: getattr(args, k) for k in SLURM_FLAGS if getattr(args, k) is not None}
    try:
        study.options["slurm"] = slurm_options(site, study.slurm_given, flags)
    except StudyError as exc:
        raise StudyError(f"SLURM options (flags, study's [slurm], {site.source}): {exc}") from None


def print_trusted_commands(study: Study) -> None:
    lines = [f"--trust-study-commands: {study.source} names commands; these will run:"]
    if study.commands["mpiexec"]:
        lines.append(f"  mpiexec (each case with ranks_per_case > 1): {study.commands['mpiexec']}")
    lines += [f"  setup (each SLURM job): {line}" for line in study.commands["setup"]]
    print("\n".join(lines), file=sys.stderr, flush=True)


class WorkerWatch:
    """--slurm: notices when the worker jobs are gone (scancel, walltime, preemption).

    Every POLL_S a thread counts the scheduler's workers and asks squeue about the cluster's jobs;
    after `timeout` seconds with neither, `lost` gets the message (the study's check raises it).
    """

    def __init__(self, client, cluster, timeout: float):
        self.client, self.cluster, self.timeout = client, cluster, timeout
        self.lost: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()

    def _run(self) -> None:
        from fluidsweep.sweep.slurm import job_ids, jobs_alive

        seen = time.monotonic()
        while not self._stop.wait(POLL_S):
            ids = job_ids(self.cluster)
            try:
                workers = self.client.scheduler_info()["workers"]
            except OSError:  # a slow answer is not a lost cluster
                workers = {"?": None}
            if workers or jobs_alive(ids):
                seen = time.monotonic()
            elif time.monotonic() - seen >= self.timeout:
                self.lost = (
                    f"the study's SLURM worker jobs ({', '.join(ids) or 'none submitted'}) are gone "
                    f"(cancelled, past their walltime or preempted) and no worker has been connected for "
                    f"{self.timeout:g} s; the finished cases are kept: run the same command again to go on"
                )
                return


class ClusterOnDemand:
    """Starts the cluster at the first case submitted: a study with nothing left to run starts none."""

    def __init__(self, study: Study, args, stack: ExitStack):
        self.study, self.args, self.stack = study, args, stack
        self.client = None
        self.watch: WorkerWatch | None = None

    def open(self):
        if self.client is None:
            self.client = self.stack.enter_context(self._client())
        return self.client

    def submit(self, *args, **kwargs):
        return self.open().submit(*args, **kwargs)

    def check(self) -> None:
        """Called while the study waits: raises ClusterLost once the --slurm workers are gone."""
        if self.watch and self.watch.lost:
            raise ClusterLost(self.watch.lost)

    @contextmanager
    def _client(self):
        from distributed import Client

        from fluidsweep.sweep.execute import default_workers, local_client

        study, args = self.study, self.args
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
                if args.dashboard:
                    print(f"dashboard: {client.dashboard_link}", file=sys.stderr)
                with WorkerWatch(client, cluster, args.worker_timeout) as self.watch:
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
    from fluidsweep.sweep.slurm import TRUSTED, render_run_job, render_sweep_job

    study = Study.from_toml(args.study, trust_commands=args.trust_study_commands)
    site = load_site(args.site)
    apply_site(study, site, args)
    out = Path(args.out) if args.out else Path("runs") / study.name
    if args.retries is not None and args.retries < 0:
        raise StudyError(f"--retries {args.retries}: must be >= 0")
    if args.worker_timeout <= 0:
        raise StudyError(f"--worker-timeout {args.worker_timeout:g}: must be > 0 seconds")
    if args.shutdown_cluster and not args.scheduler:
        raise StudyError("--shutdown-cluster goes with --scheduler (the cluster it shuts down)")
    if study.commands["source"] == TRUSTED:
        print_trusted_commands(study)
    if args.write_jobs:
        folder = Path(args.write_jobs)
        folder.mkdir(parents=True, exist_ok=True)
        write_text(folder / "run.sbatch", render_run_job(study))
        sweep_job = render_sweep_job(
            study, str(Path(args.study).resolve()), str(out.resolve()), str(site.path) if site.path else None
        )
        write_text(folder / "sweep.sbatch", sweep_job)
        print(
            f"job scripts in {folder}: run.sbatch (one MPI simulation), sweep.sbatch (this study); "
            f"commands (mpiexec, setup) from {study.commands['source']}"
        )
        return 0
    with ExitStack() as stack:
        cluster = ClusterOnDemand(study, args, stack)
        try:
            report = run_study(
                study, out, cluster, retries=args.retries, stream=None if args.quiet else sys.stderr
            )
        except ClusterLost as exc:
            print(f"\nerror: {exc}", file=sys.stderr, flush=True)
            return LOST
        if args.shutdown_cluster:
            cluster.open().shutdown()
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
