"""Generated button worlds: ``n`` buttons, their names (colours) and cap centres from a seed.

The paper's world has six buttons (``task.DEFAULT_BUTTONS`` at ``task.DEFAULT_POSITIONS``).
A generated world draws ``n`` of the :data:`PALETTE`'s colours and ``n`` of the
:data:`TABLE_CELLS`, one cap each: a grid on the robot's table inside the right arm's reach
(it holds the paper's six positions), 7.5 cm apart, more than twice the press radius, so that
no press reaches two caps. The same ``(n, seed)`` gives the same world on any machine.
"""

from __future__ import annotations

import colorsys
import itertools

import numpy as np

#: every colour a button can have, by name (RGB 0..255); the first eight are the paper's six
#: and the two the renderer always knew, unchanged
PALETTE: dict[str, tuple[int, int, int]] = {
    "red": (230, 40, 40),
    "green": (40, 200, 60),
    "blue": (50, 80, 235),
    "cyan": (40, 220, 220),
    "yellow": (235, 220, 40),
    "magenta": (220, 50, 220),
    "orange": (245, 140, 30),
    "purple": (130, 60, 200),
    "teal": (40, 210, 140),
    "azure": (40, 150, 235),
    "rose": (235, 50, 130),
    "white": (235, 235, 235),
}
MAX_BUTTONS = len(PALETTE)
CAP_Z = 0.83  # caps 3 cm above the table top (z = 0.8), as the paper's six
GRID_STEP = 0.075
#: candidate cap centres: x 0 to 0.225 m, y -0.35 to -0.05 m (the paper's six are six of them)
TABLE_CELLS: tuple[tuple[float, float, float], ...] = tuple(
    (round(GRID_STEP * i, 3), round(-0.05 - GRID_STEP * j, 3), CAP_Z)
    for i, j in itertools.product(range(4), range(5))
)


def generate_layout(n: int, seed: int) -> dict[str, tuple[float, float, float]]:
    """``n`` buttons (name -> cap centre, in observation order: the palette's order) drawn
    from ``seed``.

    :raises ValueError: ``n`` outside 1 .. :data:`MAX_BUTTONS`.
    """
    if not 1 <= n <= MAX_BUTTONS:
        raise ValueError(f"a generated world has 1 to {MAX_BUTTONS} buttons, not {n}")
    rng = np.random.default_rng(np.random.SeedSequence([n, seed]))
    colours = sorted(rng.choice(MAX_BUTTONS, n, replace=False).tolist())
    cells = rng.choice(len(TABLE_CELLS), n, replace=False).tolist()
    names = list(PALETTE)
    return {names[c]: TABLE_CELLS[cell] for c, cell in zip(colours, cells, strict=True)}


def free_cells(layout: dict[str, tuple[float, float, float]]) -> list[tuple[float, float, float]]:
    """The table cells no cap of ``layout`` is on (where a move can take a button)."""
    taken = {tuple(position) for position in layout.values()}
    return [cell for cell in TABLE_CELLS if cell not in taken]


def hue(name: str) -> float:
    """A palette colour's hue in degrees (0..360), or NaN for a grey (no hue to detect)."""
    r, g, b = (c / 255.0 for c in PALETTE[name])
    h, _, s = colorsys.rgb_to_hls(r, g, b)
    return float("nan") if s < 0.2 else 360.0 * h
