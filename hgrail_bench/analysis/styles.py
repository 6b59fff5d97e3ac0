"""Line styles for figures with one line per entry: a colour and a dash each, distinct for up
to 20 lines (and for 40 as pairs), the same for a name in every figure of one set of names.

Matplotlib's default cycle (and rliable's colour-blind palette) has 10 colours, so an 11th
line repeats the first colour. Here the 10 dark colours of tab20 go to the first ten names in
sorted order, solid; the 10 light ones to the next ten, dashed, so that a light line is told
from its dark twin by its dash as well; beyond 20 the pairs repeat with dash-dot and dotted.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

#: the dash of each group of ten names
DASHES = ("-", "--", "-.", ":")
#: the legends' font size (points): x-small (7 pt at 90 dpi) was hard to read on the page
LEGEND_FONT_SIZE = 10


@dataclass(frozen=True)
class LineStyle:
    """One line's look.

    :param color: an RGB triple in [0, 1].
    :param linestyle: a Matplotlib dash name.
    """

    color: tuple[float, float, float]
    linestyle: str

    def as_kwargs(self) -> dict[str, object]:
        return {"color": self.color, "linestyle": self.linestyle}


def line_styles(names: Iterable[str]) -> dict[str, LineStyle]:
    """A style per distinct name, assigned by the names' sorted order (deterministic: the
    order they are drawn in does not matter)."""
    # matplotlib is slow to import: only where a figure is drawn
    from matplotlib import colormaps

    tab20 = colormaps["tab20"]  # 20 listed colours: dark, light, dark, light, ...
    styles = {}
    for index, name in enumerate(sorted(set(names))):
        group = index // 10
        shade = group % 2  # 0: dark, 1: light
        red, green, blue, _ = tab20(2 * (index % 10) + shade)
        styles[name] = LineStyle((red, green, blue), DASHES[group % len(DASHES)])
    return styles


def legend_height(lines: int, base: float = 4.2) -> float:
    """A figure height (inches) with room beside it for a legend of ``lines`` entries at
    :data:`LEGEND_FONT_SIZE`."""
    return max(base, 0.8 + 0.24 * lines)
