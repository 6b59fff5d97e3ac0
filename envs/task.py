"""Backend-neutral task logic: buttons, preconditions, the schedule of graphs, the press rule.

Both backends (the kinematic twin and the robosuite Baxter) decide *where* the hand is and
*whether* it touches a button; this module alone decides what a press does.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from .layout import generate_layout

DEFAULT_BUTTONS: tuple[str, ...] = ("red", "green", "blue", "cyan", "yellow", "magenta")

# Table top at z = 0.8 (robosuite TableArena); caps 3 cm above it, in the right arm's reach.
DEFAULT_POSITIONS: dict[str, tuple[float, float, float]] = {
    "red": (0.00, -0.05, 0.83),
    "green": (0.00, -0.20, 0.83),
    "blue": (0.00, -0.35, 0.83),
    "cyan": (0.15, -0.35, 0.83),
    "yellow": (0.15, -0.20, 0.83),
    "magenta": (0.15, -0.05, 0.83),
}
DEFAULT_HOME: tuple[float, float, float] = (0.02, -0.22, 0.98)

# The protocol's epoch, defined here once: the configs' defaults (``harness/config.py``,
# ``ProtocolConfig``) and the episodes of the Gymnasium and TorchRL environments.
#: K: the trials of an epoch
TRIALS_PER_EPOCH = 8
#: T: the control steps after which a trial times out
TRIAL_STEPS = 70
#: one epoch's control steps at most: K trials of T steps
EPOCH_STEPS = TRIALS_PER_EPOCH * TRIAL_STEPS

# The paper's figure is not available; these follow its text (DESIGN.md section 3).
PRESET_GRAPHS: dict[str, dict[str, list[str]]] = {
    "G1": {
        "red": [],
        "green": ["red"],
        "blue": ["green"],
        "cyan": ["blue"],
        "yellow": [],
        "magenta": ["yellow"],
    },
    "G2": {
        "cyan": [],
        "blue": ["cyan"],
        "green": ["blue"],
        "red": ["green"],
        "magenta": [],
        "yellow": ["magenta"],
    },
    "independent": {name: [] for name in DEFAULT_BUTTONS},
}


class GraphError(ValueError):
    """A dependency graph that names unknown buttons or has a cycle."""


@dataclass(frozen=True)
class Graph:
    """Preconditions of each button as a boolean matrix.

    :param names: button names, in observation order.
    :param preconditions: ``(n, n)`` bool, ``preconditions[b, p]`` when ``p`` must be lit
        for a press of ``b`` to light it.
    """

    names: tuple[str, ...]
    preconditions: np.ndarray

    @classmethod
    def from_mapping(cls, names: Sequence[str], mapping: Mapping[str, Sequence[str]]) -> Graph:
        index = {name: i for i, name in enumerate(names)}
        matrix = np.zeros((len(names), len(names)), dtype=bool)
        for button, pres in mapping.items():
            if button not in index:
                raise GraphError(f"unknown button {button!r} (known: {', '.join(names)})")
            for pre in pres:
                if pre not in index:
                    raise GraphError(
                        f"unknown button {pre!r} in the preconditions of {button!r} "
                        f"(known: {', '.join(names)})"
                    )
                if pre == button:
                    raise GraphError(f"button {button!r} is its own precondition")
                matrix[index[button], index[pre]] = True
        graph = cls(tuple(names), matrix)
        cycle = graph.find_cycle()
        if cycle:
            raise GraphError("cyclic dependencies: " + " <- ".join(cycle))
        return graph

    def find_cycle(self) -> list[str]:
        """A cycle as a list of names (first repeated last), or ``[]`` when acyclic."""
        n = len(self.names)
        state = [0] * n  # 0 unvisited, 1 on the stack, 2 done
        stack: list[int] = []

        def visit(b: int) -> list[int]:
            state[b] = 1
            stack.append(b)
            for p in np.flatnonzero(self.preconditions[b]):
                if state[p] == 1:
                    return [*stack[stack.index(int(p)) :], int(p)]
                if state[p] == 0 and (found := visit(int(p))):
                    return found
            stack.pop()
            state[b] = 2
            return []

        for b in range(n):
            if state[b] == 0 and (found := visit(b)):
                return [self.names[i] for i in found]
        return []

    def ancestors(self) -> np.ndarray:
        """``(n, n)`` bool transitive closure: every button that must be lit before ``b``."""
        closure = self.preconditions.copy()
        for k in range(len(self.names)):
            closure |= closure[:, [k]] & closure[[k], :]
        return closure

    def order(self) -> list[int]:
        """A topological order of the buttons (preconditions first), stable in index."""
        remaining = list(range(len(self.names)))
        done = np.zeros(len(self.names), dtype=bool)
        order: list[int] = []
        while remaining:
            for b in remaining:
                if done[self.preconditions[b]].all():
                    order.append(b)
                    done[b] = True
                    remaining.remove(b)
                    break
        return order

    def edges(self) -> set[tuple[str, str]]:
        """The set of ``(precondition, button)`` pairs."""
        rows, cols = np.nonzero(self.preconditions)
        return {(self.names[p], self.names[b]) for b, p in zip(rows, cols, strict=True)}

    def to_mapping(self) -> dict[str, list[str]]:
        return {
            name: [self.names[p] for p in np.flatnonzero(self.preconditions[b])]
            for b, name in enumerate(self.names)
        }


#: a cap centre (x, y, z) in metres
Position = tuple[float, float, float]


@dataclass(frozen=True)
class Schedule:
    """The world in force as a function of the epoch: the dependency graph
    (``[(from_epoch, graph), ...]``) and the moves of buttons between epochs
    (``[(from_epoch, {button index: cap centre}), ...]``: from that epoch on, until moved
    again). A graph entry or a move is a change of the world.

    :param entries: the graphs, the first from epoch 0, in increasing order of epoch.
    :param moves: the moves, after epoch 0, in increasing order of epoch.
    """

    entries: tuple[tuple[int, Graph], ...]
    moves: tuple[tuple[int, Mapping[int, Position]], ...] = ()

    def __post_init__(self) -> None:
        starts = [start for start, _ in self.entries]
        if not starts or starts[0] != 0:
            raise GraphError("the schedule must start at epoch 0")
        if any(b <= a for a, b in itertools.pairwise(starts)):
            raise GraphError("schedule epochs must be strictly increasing")
        moved = [start for start, _ in self.moves]
        if any(start <= 0 for start in moved) or any(b <= a for a, b in itertools.pairwise(moved)):
            raise GraphError("moves must come after epoch 0, in strictly increasing order")

    def graph_at(self, epoch: int) -> Graph:
        graph = self.entries[0][1]
        for start, candidate in self.entries:
            if start <= epoch:
                graph = candidate
        return graph

    def positions_at(self, epoch: int, initial: np.ndarray) -> np.ndarray:
        """``(n, 3)`` cap centres in force at ``epoch``: ``initial`` with every move made up
        to that epoch applied (a new array)."""
        positions = np.array(initial, dtype=np.float64)
        for start, moved in self.moves:
            if start <= epoch:
                for button, position in moved.items():
                    positions[button] = position
        return positions

    @property
    def change_epochs(self) -> list[int]:
        """Epochs at which the world changes: a new graph, buttons moved, or both."""
        return sorted({start for start, _ in self.entries[1:]} | set(self.move_epochs))

    @property
    def move_epochs(self) -> list[int]:
        """Epochs at which buttons move."""
        return [start for start, _ in self.moves]


@dataclass(frozen=True)
class ButtonTask:
    """Everything a backend needs to know about the task.

    :param names: button names, in observation order.
    :param positions: ``(n, 3)`` button cap centres in the world frame (metres).
    :param home: ``(3,)`` wrist position at the start of every epoch.
    :param workspace_low: ``(3,)`` lower corner of the box the wrist is clipped to.
    :param workspace_high: ``(3,)`` upper corner.
    :param step_size: metres per unit of action, per axis (an action is in ``[-1, 1]^3``).
    :param press_radius: the kinematic backend presses a button when the wrist comes within
        this distance of its cap centre.
    :param schedule: the dependency graph in force at each epoch, and the moves of buttons
        (``positions`` is where the caps are until the first move).
    """

    names: tuple[str, ...]
    positions: np.ndarray
    home: np.ndarray
    workspace_low: np.ndarray
    workspace_high: np.ndarray
    step_size: float
    press_radius: float
    schedule: Schedule
    max_distance: float = field(init=False)

    def __post_init__(self) -> None:
        span = np.asarray(self.workspace_high) - np.asarray(self.workspace_low)
        object.__setattr__(self, "max_distance", float(np.linalg.norm(span)) + 0.5)

    @property
    def n(self) -> int:
        return len(self.names)

    def positions_at(self, epoch: int) -> np.ndarray:
        """``(n, 3)`` cap centres in force at ``epoch`` (the schedule's moves applied)."""
        return self.schedule.positions_at(epoch, self.positions)

    @classmethod
    def default(cls, graph: str | Mapping[str, Sequence[str]] = "G1") -> ButtonTask:
        names = DEFAULT_BUTTONS
        mapping = PRESET_GRAPHS[graph] if isinstance(graph, str) else graph
        return cls(
            names=names,
            positions=np.array([DEFAULT_POSITIONS[name] for name in names]),
            home=np.array(DEFAULT_HOME),
            workspace_low=np.array([-0.15, -0.50, 0.83]),
            workspace_high=np.array([0.30, 0.10, 1.15]),
            step_size=0.05,
            press_radius=0.03,
            schedule=Schedule(((0, Graph.from_mapping(names, mapping)),)),
        )

    @classmethod
    def generated(
        cls, n: int, seed: int = 0, graph: Mapping[str, Sequence[str]] | None = None
    ) -> ButtonTask:
        """A generated world of ``n`` buttons (``layout.generate_layout(n, seed)``: a config's
        ``world.layout``), the paper's workspace and home, under ``graph`` (over its buttons'
        names; left out, no dependencies)."""
        layout = generate_layout(n, seed)
        default = cls.default("independent")
        names = tuple(layout)
        return dataclasses.replace(
            default,
            names=names,
            positions=np.array([layout[name] for name in names]),
            schedule=Schedule(((0, Graph.from_mapping(names, graph or {})),)),
        )


def apply_presses(lit: np.ndarray, pressed: np.ndarray, preconditions: np.ndarray) -> np.ndarray:
    """Which presses achieve their button: pressed while every precondition is lit.

    A press of a button that is already lit achieves it again (the goal state is re-entered);
    the caller ORs the result into ``lit``. Works on any leading batch shape.

    :param lit: ``(..., n)`` bool lit state before the presses.
    :param pressed: ``(..., n)`` bool presses this step.
    :param preconditions: ``(n, n)`` bool matrix of the graph in force.
    :return: ``(..., n)`` bool activations.
    """
    # Button b is blocked when any of its preconditions p is unlit: the count of unlit
    # preconditions, sum_p ~lit[p] * preconditions[b, p], is positive. As a float32 product
    # (exact: small whole numbers) it is some 20x faster than NumPy's any() over the short last
    # axis of (..., n, n), which is half of a batched world's step.
    unlit = (~np.asarray(lit, dtype=bool)).astype(np.float32)
    blocked = unlit @ np.asarray(preconditions, dtype=np.float32).T > 0
    return pressed & ~blocked
