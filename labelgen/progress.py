"""Progress for a person or for a batch log: tqdm's bar on a terminal, else one plain line every N seconds.

A SLURM job's stderr is a file: tqdm's redrawn bar would write each refresh into it (hundreds of kB over a long
run). There a `LineProgress` writes `desc: n/total (p%) unit, elapsed, left [postfix or rate]` at most every
`LABELGEN_PROGRESS_EVERY_S` seconds (default 30) and once at the end.
"""
from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterable

EVERY_ENV = "LABELGEN_PROGRESS_EVERY_S"
DEFAULT_EVERY_S = 30.0


def progress_bar(iterable: Iterable | None = None, *, total: int | None = None, desc: str, disable: bool = False,
                 initial: int = 0, unit: str = "it", stream=None, clock=time.monotonic, **tqdm_options):
    """tqdm(...) where `stream` (default stderr) is a terminal or the bar is disabled, else a LineProgress
    with tqdm's interface as labelgen uses it (update, set_postfix(_str), close, iteration, `with`)."""
    stream = sys.stderr if stream is None else stream
    if disable or _is_terminal(stream):
        from tqdm import tqdm

        return tqdm(iterable, total=total, desc=desc, disable=disable, initial=initial, unit=unit, file=stream,
                    **tqdm_options)
    if total is None and iterable is not None and hasattr(iterable, "__len__"):
        total = len(iterable)
    return LineProgress(iterable, total=total, desc=desc, initial=initial, unit=unit, stream=stream,
                        every_s=_every_s(), clock=clock)


class LineProgress:
    """One line per `every_s` seconds of progress (and a last one at close) instead of a redrawn bar."""

    def __init__(self, iterable=None, *, total, desc, initial=0, unit="it", stream, every_s, clock):
        self.iterable, self.total, self.desc, self.unit = iterable, total, desc, unit
        self.n, self.stream, self.every_s, self.clock = initial, stream, every_s, clock
        self.postfix, self.closed = "", False
        self.started = self.last_line = clock()
        self.initial, self.written_at = initial, None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __iter__(self):
        for item in self.iterable:
            yield item
            self.update(1)
        self.close()

    def update(self, n: int = 1) -> None:
        self.n += n
        if self.clock() - self.last_line >= self.every_s:
            self._line()

    def set_postfix_str(self, postfix: str = "", refresh: bool = True) -> None:
        self.postfix = postfix

    def set_postfix(self, values: dict, refresh: bool = True) -> None:
        self.postfix = ", ".join(f"{key}={value}" for key, value in values.items())

    def close(self) -> None:
        if not self.closed and self.written_at != self.n and self.n > self.initial:
            self._line()
        self.closed = True

    def _line(self) -> None:
        now = self.clock()
        elapsed = now - self.started
        rate = (self.n - self.initial) / elapsed if elapsed > 0 else 0.0
        done = f"{self.n}/{self.total} ({100 * self.n / self.total:.0f}%)" if self.total else f"{self.n}"
        left = ""
        if self.total and rate > 0 and self.n < self.total:
            left = f", about {_clock_time((self.total - self.n) / rate)} left"
        # a caller's postfix (the run's own samples/s, train's losses) replaces the plain rate
        postfix = f" [{self.postfix}]" if self.postfix else f", {rate:.2f} {self.unit}/s"
        print(f"{self.desc}: {done} {self.unit}, {_clock_time(elapsed)} elapsed{left}{postfix}", file=self.stream,
              flush=True)
        self.last_line, self.written_at = now, self.n


def _is_terminal(stream) -> bool:
    isatty = getattr(stream, "isatty", None)
    return bool(isatty and isatty())


def _every_s() -> float:
    """LABELGEN_PROGRESS_EVERY_S if it is a positive number, else the default."""
    try:
        value = float(os.environ.get(EVERY_ENV, DEFAULT_EVERY_S))
    except ValueError:
        return DEFAULT_EVERY_S
    return value if value > 0 else DEFAULT_EVERY_S


def _clock_time(seconds: float) -> str:
    seconds = round(seconds)
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"
