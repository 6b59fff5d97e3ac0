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
    # self-contained: nothing loaded from elsewhere
    assert not re.search(r"""(src|href)=["'](?!data:)""", text)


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
    assert dom.count("<table>") == 2  # exp2's learners and privileged systems
    assert dom.count("<tr") == 2 + 2  # two header rows, the learner and the oracle
    assert "No submissions yet." in dom  # exp1
    shot = tmp_path / "shot.png"
    _headless("--hide-scrollbars", "--window-size=1200,900", f"--screenshot={shot}", page.as_uri())
    assert shot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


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
