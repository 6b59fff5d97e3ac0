"""The kinematic world's step, compiled by numba: ``KinematicWorld._move`` (the clipped
displacement, the wrist clipped to the workspace, offsets, distances and presses) and the
press rule (``envs/task.py`` ``apply_presses``, then the lit state) as one call instead of
some fifteen NumPy calls on a few dozen numbers.

Bit for bit the NumPy path's results: every operation is elementwise but the distance's sum
of three squares, which is added in ``einsum``'s order: NumPy 1.26 sums the three terms in
two-lane SIMD, ``(x² + z²) + y²`` (``tests/test_kinematic.py`` checks the identity on random
and edge-case geometry, so a NumPy that sums otherwise fails it). Selected with
the learners' kernels (``hgrail_bench/kernels.py``), so that numba is imported only when
the compiled path is.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def move(
    actions, wrist, low, high, step_size, positions, offsets, distances, inside, radius, pressed
):  # type: ignore[no-untyped-def]
    """Move every world's wrist by its clipped action (``(B, 3)``), clip it to
    ``[low, high]``, refresh ``offsets`` ``(B, n, 3)`` and ``distances`` ``(B, n)`` in place,
    and write the presses into ``pressed`` ``(B, n)``: a distance newly below ``radius``
    (``inside``, the previous step's, is updated in place). Every output is the caller's
    array: returning one from a kernel costs more than allocating it."""
    batch, n = distances.shape
    for b in range(batch):
        for k in range(3):
            a = actions[b, k]
            a = -1.0 if a < -1.0 else (1.0 if a > 1.0 else a)  # np.clip: NaN stays NaN
            w = wrist[b, k] + a * step_size
            wrist[b, k] = low[k] if w < low[k] else (high[k] if w > high[k] else w)
        for i in range(n):
            for k in range(3):
                offsets[b, i, k] = positions[i, k] - wrist[b, k]
            x, y, z = offsets[b, i, 0], offsets[b, i, 1], offsets[b, i, 2]
            distance = np.sqrt((x * x + z * z) + y * y)  # einsum's order (see above)
            distances[b, i] = distance
            now = distance < radius
            pressed[b, i] = now and not inside[b, i]
            inside[b, i] = now


@njit(cache=True, error_model="numpy")
def light(pressed, lit, preconditions, activated):  # type: ignore[no-untyped-def]
    """``apply_presses``: a press achieves its button when every precondition is lit (written
    into ``activated``), and the achieved buttons light (``lit`` in place)."""
    batch, n = lit.shape
    for b in range(batch):
        for i in range(n):
            achieved = pressed[b, i]
            for p in range(n):
                if preconditions[i, p] and not lit[b, p]:
                    achieved = False
            activated[b, i] = achieved
        for i in range(n):
            lit[b, i] = lit[b, i] or activated[b, i]
