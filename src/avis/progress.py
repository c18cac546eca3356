"""Progress of long loops on stderr: a bar on a terminal, a few plain lines in a log.

On a terminal (``stream.isatty()``) :class:`Progress` redraws one line in place with a
carriage return. Anywhere else (a file, a pipe, CI) carriage returns would pile up
into hundreds of updates on one logical line, so it writes a plain line each time
another tenth of the work is done instead: at most ten lines per loop.

Examples
--------
>>> import io
>>> log = io.StringIO()
>>> progress = Progress(1000, "co-simulation", unit="steps", stream=log, show=True)
>>> for k in range(0, 1001, 50):
...     progress.update(k)
>>> progress.close(1000)
>>> lines = log.getvalue().splitlines()
>>> len(lines), "\\r" in log.getvalue(), lines[-1].startswith("co-simulation: 100 %")
(10, False, True)
"""

from __future__ import annotations

import math
import sys
import time
from typing import TextIO

__all__ = ["Progress", "is_terminal"]

#: a plain (non-terminal) progress line is written each time this fraction is passed
LOG_FRACTION = 0.1


def is_terminal(stream: TextIO) -> bool:
    """True if ``stream`` is an interactive terminal (False for files, pipes, StringIO)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # closed or not a real stream
        return False


class Progress:
    """Progress of ``total`` units of work (``update(done)`` with the units done so far).

    ``show``: True shows progress from the start, False never, None (default) only once
    the work has taken ``after_s`` seconds (short runs stay silent). ``stream``: default
    ``sys.stderr`` (read when the object is made). ``terminal``: force the terminal
    (True) or log (False) form; default ``is_terminal(stream)``.
    """

    def __init__(self, total: int, label: str = "", *, unit: str = "steps",
                 show: bool | None = None, after_s: float = 2.0,
                 stream: TextIO | None = None, terminal: bool | None = None):
        self.total = max(int(total), 1)
        self.label = label
        self.unit = unit
        self.show = show
        self.after_s = after_s
        self.stream = sys.stderr if stream is None else stream
        self.terminal = is_terminal(self.stream) if terminal is None else terminal
        self.started = time.perf_counter()
        self.shown = False
        self._next_line = LOG_FRACTION  # fraction at which the next log line is due

    def _visible(self, elapsed: float) -> bool:
        if self.show is False:
            return False
        return self.shown or bool(self.show) or elapsed > self.after_s

    def _text(self, done: int, elapsed: float) -> str:
        fraction = min(done / self.total, 1.0)
        rate = done / elapsed if elapsed > 0 else 0.0
        eta = (self.total - done) / rate if rate > 0 else float("nan")
        prefix = f"{self.label}: " if self.label else ""
        if self.terminal:
            bar = "#" * int(30 * fraction)
            return (f"{prefix}[{bar:<30}] {100 * fraction:5.1f} %  {rate:,.0f} {self.unit}/s"
                    f"  eta {eta:5.1f} s")
        return (f"{prefix}{100 * fraction:.0f} % ({done:,} of {self.total:,} {self.unit}, "
                f"{rate:,.0f} {self.unit}/s, {elapsed:.1f} s elapsed"
                + (f", eta {eta:.1f} s)" if done < self.total else ")"))

    def update(self, done: int) -> None:
        """Report ``done`` units finished (cheap when nothing is to be written)."""
        elapsed = time.perf_counter() - self.started
        if not self._visible(elapsed):
            return
        if self.terminal:
            self.shown = True
            self.stream.write("\r" + self._text(done, elapsed))
            self.stream.flush()
            return
        fraction = done / self.total
        if fraction + 1e-12 < self._next_line:
            return
        self.shown = True
        # the next line at the next tenth, but never within half a tenth of this one
        self._next_line = (math.floor(fraction / LOG_FRACTION + 1e-9) + 1) * LOG_FRACTION
        if self._next_line - fraction < 0.5 * LOG_FRACTION:
            self._next_line += LOG_FRACTION
        self.stream.write(self._text(done, elapsed) + "\n")
        self.stream.flush()

    def close(self, done: int | None = None) -> None:
        """The work is over: a final update and, on a terminal, the end of the line."""
        done = self.total if done is None else done
        if not self.shown:
            return
        if self.terminal:
            self.update(done)
            self.stream.write("\n")
            self.stream.flush()
        elif self._next_line <= 1.0 + 1e-12:  # the last line is not written yet
            self.update(done)
