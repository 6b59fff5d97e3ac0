"""The kinematic twin: the wrist moves exactly by the commanded displacement. Pure NumPy,
vectorised over a batch of worlds, deterministic."""

from __future__ import annotations

from types import ModuleType

import numpy as np

from .. import kernels
from .task import ButtonTask
from .world import Perception, World


class KinematicWorld(World):
    """A batch of kinematic button worlds.

    A press is the wrist *entering* a button's press radius (edge-triggered, like the onset
    of contact on the robot): resting on a button does not press it again.

    :param task: buttons, home, workspace, step size and schedule.
    :param batch_size: number of worlds stepped together.
    """

    def __init__(self, task: ButtonTask, batch_size: int = 1) -> None:
        super().__init__(task, batch_size)
        self._low = np.asarray(task.workspace_low, dtype=np.float64)
        self._high = np.asarray(task.workspace_high, dtype=np.float64)
        self.wrist = np.empty((batch_size, 3))
        self._offsets = np.empty((batch_size, task.n, 3))
        self._distances = np.empty((batch_size, task.n))
        self._inside = np.zeros((batch_size, task.n), dtype=bool)
        self.reset()

    def reset(self, lit: np.ndarray | None = None) -> Perception:
        self.wrist[:] = self.task.home
        self.lit = self._initial_lit(lit)
        self._update_geometry()
        return self.perceive()

    def reset_where(self, mask: np.ndarray, lit: np.ndarray | None = None) -> Perception:
        """Reset only the worlds where ``mask`` (``(B,)`` bool) holds, as :meth:`reset`
        does (arm home, buttons off or lit as given); the other worlds keep their state."""
        mask = np.asarray(mask, dtype=bool).reshape(self.batch_size)
        self.wrist[mask] = self.task.home
        self.lit[mask] = self._initial_lit(lit)[mask]
        self._update_geometry()  # unmoved wrists press nothing
        return self.perceive()

    def _update_geometry(self) -> np.ndarray:
        np.subtract(self.positions[None], self.wrist[:, None, :], out=self._offsets)
        np.sqrt(np.einsum("bnk,bnk->bn", self._offsets, self._offsets), out=self._distances)
        inside = self._distances < self.task.press_radius
        pressed = inside & ~self._inside
        self._inside = inside
        return pressed

    def _on_positions_changed(self) -> None:
        # Offsets and distances to the caps where they are now; a cap moved onto the wrist
        # is not a press (only the wrist's own motion presses).
        self._update_geometry()

    def _move(self, actions: np.ndarray) -> np.ndarray:
        if (fast := _compiled()) is not None:  # the same bits in one call
            pressed = np.empty(self._distances.shape, dtype=bool)
            fast.move(
                actions,
                self.wrist,
                self._low,
                self._high,
                self.task.step_size,
                self.positions,
                self._offsets,
                self._distances,
                self._inside,
                self.task.press_radius,
                pressed,
            )
            return pressed
        step = np.clip(actions, -1.0, 1.0) * self.task.step_size
        np.clip(self.wrist + step, self._low, self._high, out=self.wrist)
        return self._update_geometry()

    def _light(self, pressed: np.ndarray) -> np.ndarray:
        if (fast := _compiled()) is None:
            return super()._light(pressed)
        activated = np.empty(pressed.shape, dtype=bool)
        fast.light(pressed, self.lit, self.graph.preconditions, activated)  # the same rule
        return activated

    def perceive(self) -> Perception:
        return Perception(
            self.wrist.copy(), self._offsets.copy(), self._distances.copy(), self.lit.copy()
        )


def _load() -> ModuleType:
    from . import compiled as module  # late: imports numba

    return module


#: ``envs/compiled.py`` when the compiled path is selected (``hgrail_bench/kernels.py``)
_compiled = kernels.loader(_load)
