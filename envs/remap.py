"""The hidden motor remap of the motor-remap audit (``docs/metrics.md``, "The motor-remap
audit"): a signed permutation of the three action axes, applied by the world to every action
before it moves the wrist.

An agent that learns its motion from what its actions do learns a remapped world as well as
the plain one (its action prior and its networks do not prefer an axis or a sign), while one
that scripts its motion from the known action semantics (action = the wrist's Cartesian
displacement) moves the wrong way. The verifier draws a remap with :mod:`secrets` and hands it
to the world only (``World.action_remap``, set by ``UnitRun``): it is in no
:class:`~hgrail_bench.agents.base.TaskView`, perception, config or record.
"""

from __future__ import annotations

import itertools
import secrets
from dataclasses import dataclass
from typing import Any

import numpy as np

#: every signed permutation of three axes but the identity: 3! x 2^3 - 1 = 47
_PERMS = tuple(itertools.permutations(range(3)))
_SIGNS = tuple(itertools.product((1, -1), repeat=3))


@dataclass(frozen=True)
class Remap:
    """A signed permutation of the action axes: the world moves its axis ``i`` by
    ``signs[i] * action[perm[i]]``.

    :param perm: a permutation of ``(0, 1, 2)``.
    :param signs: one of ``-1``, ``+1`` per axis.
    """

    perm: tuple[int, int, int]
    signs: tuple[int, int, int]

    def __post_init__(self) -> None:
        if sorted(self.perm) != [0, 1, 2]:
            raise ValueError(f"perm must be a permutation of (0, 1, 2), not {self.perm}")
        if len(self.signs) != 3 or any(s not in (-1, 1) for s in self.signs):
            raise ValueError(f"signs must be three of -1 and +1, not {self.signs}")

    @property
    def identity(self) -> bool:
        return self.perm == (0, 1, 2) and self.signs == (1, 1, 1)

    def apply(self, actions: np.ndarray) -> np.ndarray:
        """``(B, 3)`` actions as the world executes them (a new array)."""
        return actions[:, list(self.perm)] * np.asarray(self.signs, dtype=np.float64)

    @classmethod
    def draw(cls) -> Remap:
        """A remap other than the identity, drawn from the operating system's randomness
        (never from anything a submitter controls, and not reproducible from a seed)."""
        choices = [(p, s) for p in _PERMS for s in _SIGNS if (p, s) != ((0, 1, 2), (1, 1, 1))]
        perm, signs = secrets.choice(choices)
        return cls(perm, signs)  # type: ignore[arg-type]

    def as_json(self) -> dict[str, Any]:
        return {"perm": list(self.perm), "signs": list(self.signs)}

    def __str__(self) -> str:
        """What the world's axes x, y, z execute: ``(-y, +x, +z)`` moves x by minus the
        action's y."""
        moved = zip(self.perm, self.signs, strict=True)
        return "(" + ", ".join(f"{'+-'[s < 0]}{'xyz'[p]}" for p, s in moved) + ")"


#: the remap that changes nothing (for tests: the remapped path with the records unchanged)
IDENTITY = Remap((0, 1, 2), (1, 1, 1))
