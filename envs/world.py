"""The interface every backend implements: a batch of button worlds stepped together."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

from .layout import PALETTE
from .task import ButtonTask, Graph, apply_presses

if TYPE_CHECKING:
    from .remap import Remap

ObsMode = Literal["paper", "vector"]


@dataclass
class Perception:
    """What the agent perceives, for a batch of ``B`` worlds with ``n`` buttons.

    :param wrist: ``(B, 3)`` wrist position.
    :param offsets: ``(B, n, 3)`` vector from the wrist to each button.
    :param distances: ``(B, n)`` Euclidean distance from the wrist to each button.
    :param lit: ``(B, n)`` bool lit state.
    """

    wrist: np.ndarray
    offsets: np.ndarray
    distances: np.ndarray
    lit: np.ndarray

    def observation(self, mode: ObsMode = "paper") -> np.ndarray:
        """``paper``: ``(d_1..d_n, s_1..s_n)``; ``vector`` adds the 3-D offsets. float32."""
        parts = [self.distances, self.lit]
        if mode == "vector":
            parts.append(self.offsets.reshape(len(self.distances), -1))
        return np.concatenate(parts, axis=1, dtype=np.float32)

    def __getitem__(self, index: int | slice | np.ndarray) -> Perception:
        if isinstance(index, int):
            index = slice(index, index + 1)
        return Perception(
            self.wrist[index], self.offsets[index], self.distances[index], self.lit[index]
        )


def observation_size(n: int, mode: ObsMode) -> int:
    return 2 * n if mode == "paper" else 5 * n


class World(ABC):
    """A batch of worlds sharing one task; the backend decides where the wrist goes and what
    it touches, :func:`apply_presses` decides what lights.

    :param task: buttons, home, workspace, step size and schedule.
    :param batch_size: number of worlds stepped together.
    """

    #: the motor-remap audit's hidden signed permutation of the action axes, applied by
    #: :meth:`step` before the wrist moves (``remap.py``); ``None``: actions as given. Only the
    #: protocol sets it (``UnitRun(action_remap=...)``); an agent never holds the world.
    action_remap: Remap | None = None

    def __init__(self, task: ButtonTask, batch_size: int = 1) -> None:
        self.task = task
        self.batch_size = batch_size
        self.graph: Graph = task.schedule.graph_at(0)
        #: ``(n, 3)`` the cap centres in force (``task.positions`` until a move)
        self.positions: np.ndarray = np.array(task.positions, dtype=np.float64)
        self.lit = np.zeros((batch_size, task.n), dtype=bool)
        #: control steps taken, summed over the batch (for speed reports)
        self.steps_taken = 0

    def set_graph(self, graph: Graph) -> None:
        """Put a dependency graph in force (schedule changes happen between epochs)."""
        self.graph = graph

    def set_positions(self, positions: np.ndarray) -> None:
        """Put the ``(n, 3)`` cap centres in force (buttons move between epochs, before the
        reset that starts one); the same positions again change nothing."""
        positions = np.asarray(positions, dtype=np.float64)
        if positions.shape != self.positions.shape:
            raise ValueError(f"positions must be {self.positions.shape}, not {positions.shape}")
        if np.array_equal(positions, self.positions):
            return
        self.positions = positions.copy()
        self._on_positions_changed()

    def enter_epoch(self, epoch: int) -> Graph:
        """Put the world of ``epoch`` in force, as the task's schedule says: its graph and
        its cap positions. Returns the graph."""
        graph = self.task.schedule.graph_at(epoch)
        self.set_graph(graph)
        self.set_positions(self.task.positions_at(epoch))
        return graph

    @abstractmethod
    def reset(self, lit: np.ndarray | None = None) -> Perception:
        """Arm home, buttons off (or lit as given, broadcast over the batch)."""

    def reset_where(self, mask: np.ndarray, lit: np.ndarray | None = None) -> Perception:
        """Reset the worlds where ``mask`` (``(B,)`` bool) is true; the perception of all.
        This default resets the whole batch if any is asked for (one world: the robot)."""
        if np.asarray(mask).any():
            return self.reset(lit)
        return self.perceive()

    @abstractmethod
    def _move(self, actions: np.ndarray) -> np.ndarray:
        """Move the wrist by ``actions`` (``(B, 3)`` in ``[-1, 1]``); return the ``(B, n)``
        bool presses (hand coming into contact with a cap) of this step."""

    @abstractmethod
    def perceive(self) -> Perception:
        """The current perception."""

    def step(self, actions: np.ndarray) -> tuple[Perception, np.ndarray]:
        """One control step of every world: ``(perception, activated)``, where ``activated``
        is ``(B, n)`` bool, the buttons achieved this step (lit now by a valid press)."""
        moves = np.asarray(actions, dtype=np.float64).reshape(self.batch_size, 3)
        if self.action_remap is not None:
            moves = self.action_remap.apply(moves)
        pressed = self._move(moves)
        self.steps_taken += self.batch_size
        activated = self._light(pressed)
        self._on_lit_changed(activated)
        return self.perceive(), activated

    def _light(self, pressed: np.ndarray) -> np.ndarray:
        """The press rule: the ``(B, n)`` presses that achieve their button (every
        precondition lit), which light."""
        activated = apply_presses(self.lit, pressed, self.graph.preconditions)
        self.lit |= activated
        return activated

    def _on_lit_changed(self, activated: np.ndarray) -> None:
        """Hook for backends that show the lit state (colours on the robot)."""

    def _on_positions_changed(self) -> None:
        """Hook for backends that place the buttons (bodies on the robot): ``positions``
        has just changed."""

    def _initial_lit(self, lit: np.ndarray | None) -> np.ndarray:
        if lit is None:
            return np.zeros((self.batch_size, self.task.n), dtype=bool)
        return np.broadcast_to(np.asarray(lit, dtype=bool), (self.batch_size, self.task.n)).copy()

    def render(self, index: int = 0, size: int = 240) -> np.ndarray:
        """A top-down schematic of world ``index``: ``(size, size, 3)`` uint8. Buttons are
        discs (bright when lit), the wrist a white dot whose size shows its height."""
        low, high = self.task.workspace_low, self.task.workspace_high
        scale = (size - 1) / float(max(high[0] - low[0], high[1] - low[1]))
        ys, xs = np.mgrid[0:size, 0:size]
        image = np.full((size, size, 3), 40, dtype=np.uint8)

        def disc(centre: np.ndarray, radius_m: float, colour: np.ndarray) -> None:
            col, row = (centre[1] - low[1]) * scale, (high[0] - centre[0]) * scale
            image[(xs - col) ** 2 + (ys - row) ** 2 <= (radius_m * scale) ** 2] = colour

        for b, name in enumerate(self.task.names):
            rgb = np.array(BUTTON_RGB.get(name, (200, 200, 200)))
            disc(self.positions[b], 0.035, rgb if self.lit[index, b] else rgb // 4 + 20)
        wrist = self.perceive().wrist[index]
        height = (wrist[2] - low[2]) / max(high[2] - low[2], 1e-9)
        disc(wrist, 0.01 + 0.015 * height, np.array([255, 255, 255]))
        return image

    def close(self) -> None:
        """Release backend resources."""


#: each button colour's RGB (0..255), by name: the palette of generated worlds
BUTTON_RGB: dict[str, tuple[int, int, int]] = PALETTE
