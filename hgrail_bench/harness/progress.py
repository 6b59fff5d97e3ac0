"""Progress on stderr. A run's (:class:`RunProgress`): a bar of the epochs of all its units,
or plain lines in a log. The other commands' (``evaluate``, ``tuning``, ``bench``:
:class:`Progress`): one plain line as each piece of work ends, with the count done, the time
elapsed and an ETA from the mean time per piece so far. Plain lines read the same in a
terminal and in a log.
"""

from __future__ import annotations

import sys
import time
from typing import cast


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


class RunProgress:
    """The progress of a run: epochs of all its units, units done, elapsed and remaining time,
    labelled with the run directory; also where the run's messages go (stderr).

    :param label: the run directory.
    :param units: how many units (system x seed) the run has.
    :param units_done: how many of them are finished already.
    :param epochs: epochs per unit.
    :param epochs_done: epochs already done over all units (finished and checkpointed).
    :param show: draw the bar (messages are printed either way). When stderr is not a
        terminal (a log file, a batch job), a plain line every ``log_every_s`` seconds and at
        every finished unit stands in for the bar, which would show nothing there.
    :param log_every_s: seconds between those lines.
    """

    def __init__(
        self,
        label: str,
        units: int,
        units_done: int,
        epochs: int,
        epochs_done: int,
        show: bool,
        log_every_s: float = 600.0,
    ) -> None:
        # rich is slow to import: only when progress is shown
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self.console = Console(stderr=True)
        self.epochs = epochs
        self.bar = Progress(
            TextColumn("{task.description}"),
            BarColumn(bar_width=20),
            TextColumn("{task.completed:.0f}/{task.total:.0f} epochs of all runs,"),
            TextColumn("{task.fields[units_done]}/{task.fields[units]} runs done,"),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            console=self.console,
            disable=not show,
            speed_estimate_period=1800,  # a robot epoch can take minutes
        )
        self.task = self.bar.add_task(
            label,
            total=units * epochs,
            completed=epochs_done,
            units=units,
            units_done=units_done,
        )
        self.units_done = units_done
        self.log_lines = show and not self.console.is_terminal
        self.log_every_s = log_every_s
        self._started = self._last_line = time.monotonic()
        self._epochs_at_start = epochs_done

    def __enter__(self) -> RunProgress:
        self.bar.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.bar.stop()

    def advance(self, epochs: int) -> None:
        self.bar.advance(self.task, epochs)
        if self.log_lines and time.monotonic() - self._last_line >= self.log_every_s:
            self.say(self.status_line())

    def unit_finished(self) -> None:
        self.units_done += 1
        # A unit reported only at its end (Ray) brings its epochs with it.
        completed = max(self.units_done * self.epochs, self.bar.tasks[0].completed)
        self.bar.update(self.task, units_done=self.units_done, completed=completed)
        if self.log_lines:
            self.say(self.status_line())

    def status_line(self) -> str:
        """The bar as one plain line, for a log."""
        task = self.bar.tasks[0]
        elapsed = time.monotonic() - self._started
        rate = (task.completed - self._epochs_at_start) / elapsed if elapsed > 0 else 0.0
        total = cast(float, task.total)  # the bar is made with a total
        eta = clock((total - task.completed) / rate) if rate > 0 else "unknown"
        return (
            f"{task.description}: {task.completed:.0f}/{task.total:.0f} epochs of all runs, "
            f"{self.units_done}/{task.fields['units']} runs done, "
            f"{clock(elapsed)} elapsed, ETA {eta}"
        )

    def say(self, message: str) -> None:
        self.console.print(message, highlight=False, soft_wrap=True)  # one line, unwrapped
        self._last_line = time.monotonic()
