"""Figure line styles: distinct for 20 entries, assigned by name whatever the drawing order."""

from __future__ import annotations

from hgrail_bench.analysis.styles import line_styles


def test_twenty_names_get_twenty_distinct_looks_by_name() -> None:
    names = [f"entry-{i:02d}" for i in range(20)]
    styles = line_styles(names)
    assert len({(s.color, s.linestyle) for s in styles.values()}) == 20
    assert len({s.color for s in styles.values()}) == 20  # tab20: no colour repeats
    assert line_styles(reversed(names)) == styles  # by sorted name, not by order drawn
    # the 11th name no longer takes the first one's colour (the default cycle's repeat)
    assert styles["entry-10"].color != styles["entry-00"].color
    assert styles["entry-10"].linestyle != styles["entry-00"].linestyle
