"""Live progress of a LIGGGHTS deck, read from its files while it runs (rank 0 only).

A thread tails ``<deck>.log`` (thermo lines and ``MULTISCALE`` markers) and, for ``in.shear``,
``curves.txt`` (``fix print`` flushes each line): the phase (packing: pressure over target;
consolidation; shear: strain reached and snapshots done), steps per second and the time left.
On a terminal a tqdm bar shows it; otherwise one ``logging`` line at least every
:data:`INTERVAL` seconds (no ``\\r`` frames in log files).
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import sys
import threading
import time
from pathlib import Path

__all__ = ["watch", "Progress", "INTERVAL"]

log = logging.getLogger("multiscale.dem")

#: Seconds between two progress lines (``MULTISCALE_PROGRESS_SECONDS`` overrides it).
INTERVAL = 10.0


def _numbers(line: str) -> list[float] | None:
    try:
        return [float(w) for w in line.split()]
    except ValueError:
        return None


def _as_list(value) -> list:
    return list(value) if isinstance(value, (list, tuple)) else [value]


class Progress:
    """What a deck's files say about its progress (pure parsing; :func:`watch` drives it).

    Parameters
    ----------
    deck : str
        ``in.pack`` or ``in.shear`` (others: steps only).
    work : Path
        The deck's folder (its log, and ``curves.txt`` of in.shear).
    variables : dict
        The deck's ``-var`` values (targets and step counts).
    """

    def __init__(self, deck: str, work: Path, variables: dict):
        self.deck, self.work, self.vars = deck, Path(work), variables
        self.step, self.phase, self.detail, self.markers = 0, "starting", "", []
        self._offset, self._partial, self.total, self.bound = 0, "", None, None

    def _read_log(self) -> list[str]:
        path = self.work / f"{self.deck}.log"
        try:
            with open(path, "rb") as f:
                f.seek(self._offset)
                data = f.read()
        except OSError:
            return []
        self._offset += len(data)
        text = self._partial + data.decode(errors="replace")
        lines = text.split("\n")
        self._partial = lines.pop()
        return lines

    def update(self) -> None:
        """Read what the files gained since the last call."""
        for line in self._read_log():
            if line.startswith("MULTISCALE"):
                self.markers.append(line)
            values = _numbers(line)
            if values and len(values) >= 2 and values[0] == int(values[0]):
                self.step = int(values[0])
                if self.deck == "in.pack" and len(values) >= 8:
                    self._pack(values)
        if self.deck == "in.pack" and not self.vars.get("p_target"):
            self.phase = "running"
        if self.deck == "in.shear":
            self._shear()

    def _pack(self, values: list[float]) -> None:
        fast = int(self.vars.get("fast_steps", 0))
        target = float(self.vars["p_target"])
        if self.step <= fast:
            self.phase, self.total, self.detail = "packing: fast compaction", fast, ""
            return
        done = [m for m in self.markers if m.startswith("MULTISCALE compacted")]
        self.phase = "packing: servo with friction" if done else "packing: servo, frictionless"
        self.total = None  # the servo stops when the pressure has settled; at most max_chunks per phase
        longest = int(self.vars.get("max_chunks", 0)) * int(self.vars.get("chunk", 0))
        self.bound = (_marker_step(done[0]) + longest) if done else fast + 2 * longest
        self.detail = f"pressure {values[6]:.3g} / target {target:.3g} Pa"

    def _shear(self) -> None:
        try:
            with open(self.work / "curves.txt", "rb") as f:
                f.seek(max(0, os.fstat(f.fileno()).st_size - 4096))
                lines = f.read().decode(errors="replace").splitlines()
        except OSError:
            return
        rows = [v for v in map(_numbers, lines) if v and len(v) >= 10]
        if not rows:
            return
        last = rows[-1]
        self.step = max(self.step, int(last[0]))
        snaps = sum(m.startswith("MULTISCALE snapshot") for m in self.markers)
        labels = _as_list(self.vars.get("snaps", []))
        steps = [int(s) for s in _as_list(self.vars.get("steps", []))]
        consolidated = [m for m in self.markers if m.startswith("MULTISCALE consolidated")]
        if last[8] == 0 or not consolidated:
            sigma = float(self.vars.get("sigma", 0) or 0)
            self.phase, self.total = "consolidation", None
            self.bound = int(self.vars.get("consolidate", 0)) * int(self.vars.get("seg", 0)) + sum(steps)
            self.detail = f"platen stress {last[3]:.3g} / {sigma:.3g} Pa" if sigma else ""
            return
        start = _marker_step(consolidated[0])
        self.total = start + sum(steps)
        final = float(labels[-1]) if labels else float("nan")
        self.phase = "shear"
        self.detail = f"strain {100 * last[2]:.2f} % of {100 * final:g} %, snapshots {snaps}/{len(labels)}"


def _marker_step(line: str) -> int:
    """N of a ``MULTISCALE <what> at step N ...`` line.

    >>> _marker_step("MULTISCALE snapshot 3 at step 120000 strain 0.05")
    120000
    """
    words = line.split()
    return int(words[words.index("step") + 1])


class _Watcher(threading.Thread):
    def __init__(self, progress: Progress, interval: float, bar):
        super().__init__(name=f"progress-{progress.deck}", daemon=True)
        self.progress, self.interval, self.bar = progress, interval, bar
        self.done = threading.Event()
        self.start_time = time.monotonic()

    def run(self) -> None:
        last_step, last_line, rate = 0, self.start_time, 0.0
        tick = 1.0 if self.bar is not None else self.interval
        while not self.done.wait(tick):
            p = self.progress
            p.update()
            now = time.monotonic()
            if now - last_line < self.interval and self.bar is None:
                continue
            if p.step > last_step:
                # the deck's mean rate since it started: the log grows a thermo line at a time (every
                # 10-20 s on the paper scene), so a rate between two polls would read 0 or jump 2x
                rate = p.step / max(now - self.start_time, 1e-9)
                last_step = p.step
            # before the first step LIGGGHTS is still setting up (the data file, first neighbour lists)
            line = _line(p, rate) if p.step else p.phase
            if self.bar is not None:
                self.bar.set_description_str(f"DEM {p.deck}", refresh=False)
                self.bar.set_postfix_str(line, refresh=True)
            else:
                log.info("DEM %s: %s", p.deck, line)
            last_line = now


def _line(p: Progress, rate: float) -> str:
    """A progress line: phase, detail, step (of the phase's total), rate [steps/s] and time left."""
    left = ""
    if p.total and rate > 0 and p.total > p.step:
        left = f", about {_clock((p.total - p.step) / rate)} left"
    elif p.bound and rate > 0 and p.bound > p.step:
        left = f", at most {_clock((p.bound - p.step) / rate)} left"
    of = f" of {p.total}" if p.total else ""
    return f"{p.phase}: {p.detail + ', ' if p.detail else ''}step {p.step}{of}, {rate:.0f} steps/s{left}"


def _clock(seconds: float) -> str:
    """``m:ss``, or ``h:mm:ss`` from one hour, of a duration [s]; ``?`` when not finite.

    >>> _clock(75.4), _clock(3725), _clock(float("inf"))
    ('1:15', '1:02:05', '?')
    """
    if not math.isfinite(seconds):
        return "?"
    seconds = int(round(seconds))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}" if seconds >= 3600 else \
        f"{seconds // 60}:{seconds % 60:02d}"


def _bar():
    """A tqdm bar on a terminal (stderr), else ``None``."""
    if not sys.stderr.isatty():
        return None
    try:
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm(total=None, bar_format="{desc} {elapsed} {postfix}", file=sys.stderr, leave=False)


@contextlib.contextmanager
def watch(deck: str, work: Path, variables: dict, active: bool = True):
    """Report the progress of ``deck`` running in ``work`` while the ``with`` body runs.

    Parameters
    ----------
    deck, work, variables
        See :class:`Progress`.
    active : bool
        ``False`` on every rank but rank 0: nothing is reported.

    Yields
    ------
    Progress or None
        The :class:`Progress` a background thread updates (and reports every
        ``MULTISCALE_PROGRESS_SECONDS``, default :data:`INTERVAL` [s]); ``None`` when not ``active``.
    """
    if not active:
        yield None
        return
    interval = float(os.environ.get("MULTISCALE_PROGRESS_SECONDS", INTERVAL))
    log.info("DEM %s: live log %s", deck, Path(work) / f"{deck}.log")
    bar = _bar()
    watcher = _Watcher(Progress(deck, work, variables), interval, bar)
    watcher.start()
    try:
        yield watcher.progress
    finally:
        watcher.done.set()
        watcher.join()
        if bar is not None:
            bar.close()
