"""Progress of the commands that are not runs (``evaluate``, ``tuning``, ``bench``): one plain
line on stderr as each piece of work ends, with the count done, the time elapsed and an ETA
from the mean time per piece so far. Plain lines read the same in a terminal and in a log.
"""

from __future__ import annotations

import sys
import time


def clock(seconds: float) -> str:
    minutes, secs = divmod(int(seconds), 60)
    return f"{minutes // 60}:{minutes % 60:02d}:{secs:02d}"


class Progress:
    """Counts pieces of work done and says so.

    :param label: what is being done (``evaluate runs/exp1 on robosuite``).
    :param total: how many pieces.
    :param noun: what a piece is, plural (``seeds``, ``tasks``, ``timings``).
    :param show: print the lines (on the stderr of the moment); ``False`` counts silently.
    """

    def __init__(self, label: str, total: int, noun: str, show: bool = True) -> None:
        self.label, self.total, self.noun, self.show = label, total, noun, show
        self.done = 0
        self._started = time.monotonic()

    def line(self) -> str:
        elapsed = time.monotonic() - self._started
        left = self.total - self.done
        eta = clock(elapsed / self.done * left) if self.done else "unknown"
        return (
            f"{self.label}: {self.done}/{self.total} {self.noun} done, {clock(elapsed)} "
            f"elapsed, ETA {eta if left else '0:00:00'}"
        )

    def say(self, message: str) -> None:
        if self.show:
            print(f"{self.label}: {message}", file=sys.stderr, flush=True)

    def advance(self, what: str = "") -> None:
        """One more piece done (``what``: which, appended to the line)."""
        self.done += 1
        if self.show:
            print(self.line() + (f" ({what})" if what else ""), file=sys.stderr, flush=True)
