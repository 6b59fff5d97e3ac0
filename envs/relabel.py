"""The hidden graph relabelling of the motor-remap audit (``docs/metrics.md``, "The motor-remap
audit"): a permutation of the buttons applied to every dependency graph of the schedule (and
to the decoys), the world itself (names, colours, positions, moves, perception) unchanged.

The graphs of the suites are public and a task's world identifies its graph, so an agent can
carry a table of graphs keyed by what it sees. Under a relabelling the button that plays the
part of button ``i`` is button ``perm[i]``: the table returns the graph of the plain world,
which is not the one in force, while a learner faces a graph of the same structure (the same
chains, fan-ins and changes, on other buttons). The verifier draws a relabelling with
:mod:`secrets` and gives the re-run a config whose graphs are relabelled
(``leaderboard/replicate.py:relabelled_config``); the config's graphs never reach an agent
(it is told its :class:`~hgrail_bench.agents.base.TaskView`: names, step size, press radius,
perception), only the protocol and the world use them, and a system that declares
``privileged: ("graph",)`` is told the relabelled graph, the one in force.
"""

from __future__ import annotations

import secrets
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .task import Graph

#: draws of a permutation before :meth:`Relabel.draw` gives up finding one that changes a graph
#: (every permutation of a schedule of graphs without edges changes nothing: nothing to hide)
DRAW_TRIES = 200


@dataclass(frozen=True)
class Relabel:
    """A permutation of the buttons: the button that plays the part of button ``i`` of the
    graphs is button ``perm[i]`` (``i`` needs ``j`` in the plain graph, ``perm[i]`` needs
    ``perm[j]`` in the relabelled one).

    :param perm: a permutation of ``0 .. n - 1``, ``n`` the buttons.
    """

    perm: tuple[int, ...]

    def __post_init__(self) -> None:
        if sorted(self.perm) != list(range(len(self.perm))):
            last = len(self.perm) - 1
            raise ValueError(f"perm must be a permutation of 0..{last}, not {self.perm}")

    @property
    def identity(self) -> bool:
        return self.perm == tuple(range(len(self.perm)))

    def graph(self, graph: Graph) -> Graph:
        """``graph`` relabelled (a new graph on the same names)."""
        if len(graph.names) != len(self.perm):
            raise ValueError(f"a relabelling of {len(self.perm)} buttons for {len(graph.names)}")
        inverse = np.argsort(self.perm)
        return Graph(graph.names, graph.preconditions[np.ix_(inverse, inverse)])

    def mapping(
        self, names: Sequence[str], mapping: Mapping[str, Sequence[str]]
    ) -> dict[str, list[str]]:
        """A config's ``{button: [preconditions]}`` relabelled (every button a key, in the
        order of ``names``)."""
        return self.graph(Graph.from_mapping(names, mapping)).to_mapping()

    def buttons(self, names: Sequence[str], chosen: Sequence[str]) -> list[str]:
        """Buttons named in ``chosen`` (decoys) relabelled."""
        index = {name: i for i, name in enumerate(names)}
        return [names[self.perm[index[name]]] for name in chosen]

    def changes(self, graphs: Sequence[Graph]) -> bool:
        """Whether it changes at least one of ``graphs`` (it is not an automorphism of all)."""
        return any(not np.array_equal(self.graph(g).preconditions, g.preconditions) for g in graphs)

    @classmethod
    def draw(cls, graphs: Sequence[Graph]) -> Relabel:
        """A relabelling of the buttons of ``graphs`` (a schedule's), uniform among those
        that change at least one of them, drawn from the operating system's randomness
        (never from anything a submitter controls, and not reproducible from a seed).
        Where :data:`DRAW_TRIES` draws change none (graphs without edges, which no table
        needs), the last one drawn: it changes nothing."""
        n = len(graphs[0].names)
        order = list(range(n))
        for _ in range(DRAW_TRIES):
            secrets.SystemRandom().shuffle(order)
            drawn = cls(tuple(order))
            if drawn.changes(graphs):
                return drawn
        return drawn

    def as_json(self) -> dict[str, Any]:
        return {"perm": list(self.perm)}

    @classmethod
    def from_json(cls, stored: Mapping[str, Any]) -> Relabel:
        return cls(tuple(int(i) for i in stored["perm"]))

    def __str__(self) -> str:
        """``[2 0 1 3]``: button 0's part is played by button 2, 1's by 0, ..."""
        return "[" + " ".join(str(i) for i in self.perm) + "]"
