"""Progress of a long run: a bar on an interactive terminal, plain periodic log lines otherwise."""

from __future__ import annotations

import sys
import time


class Progress:
    """Reports simulated time, rate and ETA. `quiet` silences it; `stream` defaults to stderr."""

    def __init__(
        self,
        t_end: float,
        *,
        quiet: bool = False,
        stream=None,
        label: str = "run",
        log_every_s: float = 30.0,
    ):
        self.t_end = t_end
        self.quiet = quiet
        self.stream = stream or sys.stderr
        self.label = label
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.start = time.perf_counter()
        self.t0 = None
        self.last_log = -1.0
        self.log_every_s = log_every_s

    def update(self, t: float, extra: str = "") -> None:
        if self.quiet:
            return
        now = time.perf_counter()
        if self.t0 is None:
            self.t0 = t
        elapsed = now - self.start
        frac = t / self.t_end if self.t_end > 0 else 1.0
        rate = (t - self.t0) / elapsed if elapsed > 0 else 0.0
        eta = (self.t_end - t) / rate if rate > 0 else float("nan")
        text = (
            f"{self.label}: t = {t:.4g} / {self.t_end:.4g} s ({100 * frac:5.1f} %), "
            f"{rate:.3g} sim-s/s, ETA {_clock(eta)}{' ' + extra if extra else ''}"
        )
        if self.tty:
            width = 24
            full = int(width * min(frac, 1.0))
            self.stream.write(f"\r[{'#' * full}{'.' * (width - full)}] {text}\033[K")
            self.stream.flush()
        elif self.last_log < 0 or now - self.last_log >= self.log_every_s or frac >= 1.0:
            self.stream.write(text + "\n")
            self.stream.flush()
            self.last_log = now

    def close(self) -> None:
        if self.tty and not self.quiet:
            self.stream.write("\n")
            self.stream.flush()


def _clock(seconds: float) -> str:
    if seconds != seconds:
        return "--:--"
    seconds = int(seconds)
    h, rest = divmod(seconds, 3600)
    m, s = divmod(rest, 60)
    return f"{h}:{m:02d}:{s:02d}" if h else f"{m:02d}:{s:02d}"
