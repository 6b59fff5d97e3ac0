"""The leaderboard's HTML page: built from synthetic submissions, opened in headless Chromium
(tables in the DOM, every embedded image decoded), and the committed page regenerated."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml
from test_leaderboard import mark_verified
from test_report import fake_run, tiny_config

from hgrail_bench.harness.metrics import METRIC
from hgrail_bench.leaderboard.submissions import RANKING_RULE, build, submit

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(
    CHROMIUM is None, reason="headless Chromium not installed (Debian: apt-get install chromium)"
)
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def page(tmp_path: Path) -> Path:
    """A page of two entries under a tiny exp2 (with a change): a learner and the oracle."""
    official = tmp_path / "configs"
    official.mkdir()
    for name, change in (("exp1", False), ("exp2", True)):
        (official / f"{name}.yaml").write_text(yaml.safe_dump(tiny_config(change).resolved()))
    run = fake_run(tmp_path / "run", tiny_config())
    folder = tmp_path / "submissions"
    folder.mkdir()
    for system in ("random", "oracle"):
        mark_verified(folder, submit(run, system, folder, "Team", official))
    out = tmp_path / "index.html"
    build(folder, tmp_path / "README.md", official, out_html=out)
    return out


def _headless(*args: str, timeout: int = 120) -> str:
    command = [CHROMIUM or "chromium", "--headless", "--no-sandbox", "--disable-gpu", *args]
    done = subprocess.run(command, capture_output=True, text=True, timeout=timeout, check=True)
    return done.stdout


def test_the_page_says_what_every_column_measures(page: Path) -> None:
    text = page.read_text()
    assert RANKING_RULE in text
    headers = re.findall(r"<th>([^<]*)</th>", text)
    metric_headers = [h for h in headers if h not in ("rank", "name", "system", "code", "seeds")]
    metric_headers = [
        h for h in metric_headers if h not in ("config hash", "verified (seeds re-run, when, CPU)")
    ]
    # of the columns that decide the track (tracks.py), the reason and declarations are no metric
    not_metrics = {"track: why", "scripted motion (declared)", "perception (declared)"}
    metric_headers = [h for h in metric_headers if h not in not_metrics]
    assert metric_headers and all(re.match(r"(task|skill) competence", h) for h in metric_headers)
    assert f"task competence{METRIC['epochs_to_90'].leaderboard}" in headers
    assert "task competence: final by goal depth 0/1/2/3" in headers
    assert '<tr class="privileged"><td><span class="badge">privileged</span>' in text
    # self-contained: nothing loaded from elsewhere (links within the page only)
    assert not re.search(r"""(src|href)=["'](?!data:|#)""", text)


@needs_chromium
def test_the_page_renders_in_headless_chromium(page: Path, tmp_path: Path) -> None:
    # A copy with a probe that writes what the browser decoded into the DOM
    probe = page.read_text().replace(
        "</body>",
        "<script>document.body.dataset.images = Array.from(document.images)"
        ".map(i => i.complete ? i.naturalWidth : 0).join(',');</script></body>",
    )
    probed = tmp_path / "probed.html"
    probed.write_text(probe)
    dom = _headless("--virtual-time-budget=5000", "--dump-dom", probed.as_uri())
    widths = [int(w) for w in re.search(r'data-images="([^"]*)"', dom).group(1).split(",")]
    assert len(widths) == 3 and all(w > 100 for w in widths)  # two curves and a profile
    # exp2's learners and privileged systems, each a ranking part and its details
    assert dom.count('<table class="ranking">') == 2
    assert dom.count('<table class="details">') == 2
    assert dom.count("<tr") == 2 * (2 + 2)  # per part, two header rows, the learner, the oracle
    assert "No submissions yet." in dom  # exp1
    shot = tmp_path / "shot.png"
    _headless("--hide-scrollbars", "--window-size=1200,900", f"--screenshot={shot}", page.as_uri())
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


#: the window the page is read in: a common laptop screen
WINDOW = (1366, 768)
#: writes into the DOM, per ranking table, whether its ranking header is in the window's width
#: (left edge at 0 or right of it, right edge inside) and where the contents list is
_VIEWPORT_PROBE = """<script>
const cells = Array.from(document.querySelectorAll("table.ranking th.ranking"));
document.body.dataset.tables = document.querySelectorAll("table.ranking").length;
document.body.dataset.inView = cells.map(c => {
  const r = c.getBoundingClientRect();
  return r.left >= 0 && r.right <= window.innerWidth ? 1 : 0; }).join(",");
document.body.dataset.width = window.innerWidth;
</script></body>"""


def _ranking_in_view(page: Path, tmp_path: Path) -> tuple[int, list[int], int]:
    """The ranking tables of ``page`` read at :data:`WINDOW`: how many, whether each one's
    ranking header is within the width, and that width."""
    probed = tmp_path / "viewport.html"
    probed.write_text(page.read_text().replace("</body>", _VIEWPORT_PROBE, 1))
    size = f"--window-size={WINDOW[0]},{WINDOW[1]}"
    dom = _headless(
        "--hide-scrollbars", size, "--virtual-time-budget=5000", "--dump-dom", probed.as_uri()
    )
    found = dict(re.findall(r'data-(tables|in-view|width)="([^"]*)"', dom))
    in_view = [int(v) for v in found["in-view"].split(",") if v]
    return int(found["tables"]), in_view, int(found["width"])


@needs_chromium
def test_every_ranking_column_is_in_view_at_1366_by_768(page: Path, tmp_path: Path) -> None:
    tables, in_view, width = _ranking_in_view(page, tmp_path)
    assert width == WINDOW[0]
    assert tables == 2 and in_view == [1, 1]
    text = page.read_text().replace("\n", "")
    # per table: rank, name, system, then the ranking figure with its CI
    assert '<tr><th>rank</th><th>name</th><th>system</th><th class="ranking">' in text
    assert '<nav id="contents">' in text and '<a href="#exp2-learnt-skills">' in text


@needs_chromium
def test_the_committed_page_shows_every_ranking_column_at_1366_by_768(tmp_path: Path) -> None:
    committed = ROOT / "leaderboard" / "index.html"
    if not committed.is_file():
        pytest.skip("no committed page")
    tables, in_view, _ = _ranking_in_view(committed, tmp_path)
    assert tables >= 10 and in_view == [1] * tables
    shot = tmp_path / "shot.png"
    size = f"--window-size={WINDOW[0]},{WINDOW[1]}"
    _headless("--hide-scrollbars", size, f"--screenshot={shot}", committed.as_uri())
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_the_robot_calibration_is_shown_in_the_robot_section_only() -> None:
    text = (ROOT / "leaderboard" / "README.md").read_text()
    if "## exp1_robot" not in text:
        pytest.skip("no committed page")
    sections = re.split(r"^## ", text, flags=re.M)
    with_calibration = [s.split("\n", 1)[0] for s in sections if "Robot calibration" in s]
    with_picture = [s.split("\n", 1)[0] for s in sections if "baxter_oracle.png" in s]
    assert with_calibration == with_picture == ["exp1_robot"]
    # every section whose tables show "kept" says what it is and why it can exceed 100%
    for section in sections:
        if "kept on the robot (robot / twin)" in section:
            assert "it exceeds 100% where" in section


def _without_images(text: str) -> str:
    return re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]*", "data:image/png;base64,...", text)


def test_the_committed_page_is_regenerated_from_the_submissions(tmp_path: Path) -> None:
    root = ROOT / "leaderboard"
    if not list((root / "submissions").glob("*.json*")):
        pytest.skip("no committed submissions")
    out = tmp_path / "index.html"
    text = build(root / "submissions", tmp_path / "README.md", out_html=out).text
    assert text == (root / "README.md").read_text()
    # every table and caption as committed (the PNGs' bytes depend on fonts and versions)
    assert _without_images(out.read_text()) == _without_images((root / "index.html").read_text())


def test_tables_scroll_in_their_own_box_with_rank_and_name_in_view() -> None:
    from hgrail_bench.leaderboard.page import STYLE

    rules = dict(re.findall(r"([^{}]+)\{([^}]*)\}", STYLE))
    table = next(body for selector, body in rules.items() if selector.strip().endswith("table"))
    assert "display: block" in table and "overflow-x: auto" in table
    name = next(v for k, v in rules.items() if "th:nth-child(2)" in k)
    rank = next(v for k, v in rules.items() if "th:first-child" in k)
    assert "position: sticky" in name and "left: 6.5em" in name
    assert "position: sticky" in rank and "width: 6.5em" in rank


def test_the_curves_legend_is_outside_the_plot_area() -> None:
    from hgrail_bench.leaderboard.page import curves_figure

    rng = np.random.default_rng(0)
    entry = {
        "name": "Team",
        "system": "random",
        "privileged": False,
        "curves": {"epochs": [0, 10, 20], "task_competence": rng.random((3, 3)).tolist()},
    }
    figure = curves_figure([entry], "task_competence", [10], "exp2")
    (axes,) = figure.axes
    assert axes.get_legend() is None and len(figure.legends) == 1
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(figure).draw()
    legend = figure.legends[0].get_window_extent()
    assert legend.x0 >= axes.get_window_extent().x1  # right of the axes: it covers no curve
