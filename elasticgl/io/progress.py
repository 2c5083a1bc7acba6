"""A tiny dependency-free progress bar for the terminal.

    with ProgressBar(len(times), label="happy.mp4") as bar:
        for t in times:
            ...
            bar.update()

draws ``happy.mp4 [#####...............] 12/48 frames 3.1 fps ETA 0:11`` on one line,
redrawn in place with ``\\r`` at most ``1 / min_interval`` times a second, and ends the line
at close. By default it draws only when the stream is a terminal, so CI logs, pipes and tests
stay clean; pass ``enabled=True`` (with e.g. a ``StringIO``) to force it on.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from types import TracebackType
from typing import TextIO


def format_duration(seconds: float) -> str:
    """``h:mm:ss`` (or ``m:ss`` under an hour) for a number of seconds; ``-:--`` if unknown."""
    if not math.isfinite(seconds) or seconds < 0:
        return "-:--"
    total = round(seconds)
    hours, rest = divmod(total, 3600)
    minutes, secs = divmod(rest, 60)
    if hours:
        return f"{hours}:{minutes:02d}:{secs:02d}"
    return f"{minutes}:{secs:02d}"


def _is_tty(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError, OSError):
        return False


class ProgressBar:
    """A one-line progress bar: ``label [#####.....] 12/48 frames 3.1 fps ETA 0:11``.

    Parameters
    ----------
    total
        The number of steps expected; ``None`` (or 0) when unknown: then no bar and no ETA.
    label
        Text before the bar (e.g. the output file name).
    stream
        Where to draw; ``None`` means ``sys.stderr`` as it is when the bar is made.
    enabled
        ``None``: draw only when ``stream`` is a terminal. ``True`` / ``False`` force it.
    unit
        The word after the counts (``frames``).
    width
        Characters inside the brackets.
    min_interval
        Seconds between redraws at least (0.1: at most ~10 redraws a second); the last step
        and :meth:`close` always draw.
    clock
        A monotonic clock in seconds (for tests).
    """

    def __init__(
        self,
        total: int | None,
        *,
        label: str = "",
        stream: TextIO | None = None,
        enabled: bool | None = None,
        unit: str = "frames",
        width: int = 20,
        min_interval: float = 0.1,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.total = int(total) if total else None
        self.label = label
        self.stream = sys.stderr if stream is None else stream
        self.enabled = _is_tty(self.stream) if enabled is None else bool(enabled)
        self.unit = unit
        self.width = max(1, int(width))
        self.min_interval = float(min_interval)
        self._clock = clock
        self.count = 0
        self._start = clock()
        self._last_draw: float | None = None
        self._last_len = 0
        self._closed = False

    # -- drawing ------------------------------------------------------------------------
    def _line(self, now: float, *, final: bool = False) -> str:
        elapsed = now - self._start
        rate = self.count / elapsed if elapsed > 0 else math.nan
        parts = [self.label] if self.label else []
        if self.total:
            filled = min(self.width, self.count * self.width // self.total)
            parts.append("[" + "#" * filled + "." * (self.width - filled) + "]")
            parts.append(f"{self.count}/{self.total} {self.unit}")
        else:
            parts.append(f"{self.count} {self.unit}")
        parts.append(f"{rate:.1f} fps" if math.isfinite(rate) else "-.- fps")
        if final:
            parts.append(f"in {format_duration(elapsed)}")
        elif self.total:
            remaining = (self.total - self.count) / rate if rate > 0 else math.nan
            parts.append(f"ETA {format_duration(remaining)}")
        return " ".join(parts)

    def _draw(self, now: float, *, final: bool = False) -> None:
        line = self._line(now, final=final)
        pad = " " * max(0, self._last_len - len(line))
        self.stream.write("\r" + line + pad)
        self.stream.flush()
        self._last_len = len(line)
        self._last_draw = now

    # -- public -------------------------------------------------------------------------
    def update(self, n: int = 1) -> None:
        """Advance by ``n`` steps; redraw if ``min_interval`` has passed or the end is reached."""
        if self._closed:
            raise ValueError("update() on a closed ProgressBar")
        self.count += n
        if not self.enabled:
            return
        now = self._clock()
        due = self._last_draw is None or now - self._last_draw >= self.min_interval
        if due or (self.total is not None and self.count >= self.total):
            self._draw(now)

    def write(self, text: str) -> None:
        """Print ``text`` on a line of its own, above the bar (which is redrawn after it).

        A bar being drawn is cleared first, so a message never runs on from the bar's line;
        with the bar off this is a plain ``print(text, file=stream)``.
        """
        drawn = self.enabled and self._last_draw is not None and not self._closed
        if drawn:
            self.stream.write("\r" + " " * self._last_len + "\r")
        self.stream.write(text + "\n")
        if drawn:
            self._last_len = 0
            self._draw(self._clock())
        else:
            self.stream.flush()

    def close(self) -> None:
        """Draw the final state (with the elapsed time) and end the line. Idempotent."""
        if self._closed:
            return
        self._closed = True
        if self.enabled:
            self._draw(self._clock(), final=True)
            self.stream.write("\n")
            self.stream.flush()

    def __enter__(self) -> ProgressBar:
        if self.enabled:
            self._draw(self._clock())
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        # Also on an exception: the line is ended so an error message starts on a fresh line.
        self.close()
