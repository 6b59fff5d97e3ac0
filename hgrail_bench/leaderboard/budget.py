"""The wall-clock budget of a built-in seed's re-run (``verify --rerun``, ``verify-pr``,
``audit``): a fabricated submission whose records declare a costly but valid config must not
hold a verifier for hours.

The budget comes from the protocol, never from the submission: the seed's training steps at
most (``epochs x trials_per_epoch x trial_steps``) times a ceiling per step
(:data:`STEP_SECONDS`, by backend: the slowest reference system's measured cost per step with
room to spare), and never under :data:`MIN_SEED_SECONDS` (imports and compiling the kernels).
``--seed-budget S`` sets another. A seed that passes it stops (checked after every epoch,
and interrupted within the epoch by a timer where the re-run is in the main thread) with one
line and writes no ledger line (no verdict: slowness is no evidence against the records, and
an entry without a passing line ranks nothing). An outside agent's re-run is bounded by its
sandbox instead (``harness/sandbox.py``).
"""

from __future__ import annotations

import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from types import FrameType

from ..envs.backends import BACKENDS
from ..errors import UserError
from ..harness.config import RunConfig

#: seconds a training step may take at most, on the twin and on the robot: about 4x the
#: slowest reference system's measured cost (exp1 ``flat_sac``: 1,563 s a seed for at most
#: 280,000 steps on a loaded machine, 5.6 ms; exp1_robot H-GRAIL: 5,446 s for 168,000,
#: 32 ms), evaluations included
STEP_SECONDS = {"twin": 0.025, "robot": 0.125}
#: the least budget of a seed, however short its protocol (the imports, the kernels' compile)
MIN_SEED_SECONDS = 600.0


class OverBudget(UserError):
    """A re-run seed passed its wall-clock budget (:class:`SeedBudget`): one line."""


@dataclass(frozen=True)
class SeedBudget:
    """The wall seconds a seed's re-run may take, and where the figure comes from."""

    seconds: float
    basis: str

    def exceeded(self, at: str) -> OverBudget:
        return OverBudget(
            f"the re-run passed its budget of {self.seconds:,.0f} s a seed ({self.basis}) at {at}"
        )


def seed_budget(config: RunConfig, seconds: float | None = None) -> SeedBudget:
    """The budget of one seed of ``config``: ``seconds`` when given (``--seed-budget``),
    else its protocol's training steps times :data:`STEP_SECONDS` of its backend, at least
    :data:`MIN_SEED_SECONDS`."""
    if seconds is not None:
        return SeedBudget(seconds, "set by --seed-budget")
    protocol = config.protocol
    steps = protocol.epochs * protocol.trials_per_epoch * protocol.trial_steps
    kind = "twin" if BACKENDS[config.backend].twin else "robot"
    derived = steps * STEP_SECONDS[kind]
    if derived < MIN_SEED_SECONDS:
        return SeedBudget(MIN_SEED_SECONDS, "the least a seed gets")
    basis = f"{steps:,} training steps at {STEP_SECONDS[kind]} s a step on the {kind}"
    return SeedBudget(derived, basis)


@contextmanager
def wall_clock(budget: SeedBudget, where: Callable[[], str]) -> Iterator[Callable[[], bool]]:
    """Run a seed under ``budget``: yields the check a run asks after every epoch (true once
    the budget is spent); in the main thread, with no other timer set, a timer also raises
    :class:`OverBudget` within an epoch (``where()`` says at what point of the run)."""
    deadline = time.monotonic() + budget.seconds

    def spent() -> bool:
        return time.monotonic() > deadline

    def on_alarm(signum: int, frame: FrameType | None) -> None:
        raise budget.exceeded(where())

    timed = (
        threading.current_thread() is threading.main_thread()
        and signal.getsignal(signal.SIGALRM) in (signal.SIG_DFL, None)
        and signal.getitimer(signal.ITIMER_REAL)[0] == 0
    )
    if timed:
        signal.signal(signal.SIGALRM, on_alarm)
        signal.setitimer(signal.ITIMER_REAL, budget.seconds)
    try:
        yield spent
    finally:
        if timed:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, signal.SIG_DFL)
