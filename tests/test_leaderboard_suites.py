"""Suite submissions on the leaderboard: a tiny official suite run by the runner, submitted,
verified, tabled in the Markdown and the HTML page with the suite report's numbers, and every
mismatch or forgery refused naming the task."""

from __future__ import annotations

import gzip
import io
import json
import re
import shutil
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from rich.console import Console
from test_leaderboard import mark_verified
from test_report import EPOCHS, EVERY, K, fake_run, tiny_config

from hgrail_bench.analysis.suite_report import METRICS, format_interval, report_suite
from hgrail_bench.cli.main import main
from hgrail_bench.errors import UserError
from hgrail_bench.harness.config import parse_config
from hgrail_bench.harness.run_dir import RunDir
from hgrail_bench.harness.runner import run as run_benchmark
from hgrail_bench.harness.suites import load_suite, run_suite
from hgrail_bench.harness.summary import write_summary
from hgrail_bench.leaderboard import schema as leaderboard_schema
from hgrail_bench.leaderboard.submissions import build, submit, verify
from hgrail_bench.leaderboard.suites import SUITE_RANKING_RULE

TASKS = ["rand_test_d1_0", "rand_test_d2_0"]


TINY_PROTOCOL = {"epochs": 4, "eval_every": 2, "trials_per_epoch": 4, "trial_steps": 15}


def _suite_file(path: Path, split: str, protocol: dict[str, int] = TINY_PROTOCOL) -> Path:
    """A two-task suite of random graphs (depths 1 and 2) at a tiny budget."""
    suite = {
        "purpose": f"tiny random graphs, {split} split",
        "defaults": {
            "seeds": 3,
            "protocol": protocol,
            "metrics": {"bootstrap": 200},
            "systems": {"random": {}, "oracle": {}},
        },
        "random_graphs": {"split": split, "depths": [1, 2], "per_depth": 1},
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(suite))
    return path


def _run(suite_file: Path, out: Path) -> Path:
    def run_task(config: Any, task_dir: Path) -> dict[str, Any]:
        return run_benchmark(config, task_dir, workers=1, show_progress=False)

    run_suite(load_suite(str(suite_file)), out, run_task)
    return out


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Official configs (tiny exp1/exp2 and a tiny random-test), the suite run once, its
    report's aggregate.json, and a non-official random-dev run."""
    root = tmp_path_factory.mktemp("suites")
    official = root / "configs"
    official.mkdir()
    for name, change in (("exp1", False), ("exp2", True)):
        (official / f"{name}.yaml").write_text(yaml.safe_dump(tiny_config(change).resolved()))
    test_file = _suite_file(official / "suites" / "random-test.yaml", "test")
    suite_dir = _run(test_file, root / "random-test")
    report_suite(suite_dir, Console(file=io.StringIO(), width=200))
    dev_dir = _run(_suite_file(root / "elsewhere" / "random-dev.yaml", "development"), root / "dev")
    return {"root": root, "official": official, "suite": suite_dir, "dev": dev_dir}


@pytest.fixture
def submission(world: dict[str, Path], tmp_path: Path) -> Path:
    return submit(world["suite"], "random", tmp_path / "sub.json", "Uniform", world["official"])


def test_a_suite_run_is_submitted_verified_and_tabled(
    world: dict[str, Path], tmp_path: Path
) -> None:
    folder = tmp_path / "submissions"
    folder.mkdir()
    paths = {
        system: submit(world["suite"], system, folder, name, world["official"])
        for system, name in (("random", "Uniform"), ("oracle", "Oracle"))
    }
    assert paths["random"].name == "Uniform_random-test_random.json.gz"
    data = json.loads(gzip.decompress(paths["random"].read_bytes()))
    assert data["suite"] == "random-test" and list(data["tasks"]) == TASKS
    for task in TASKS:
        held = data["tasks"][task]
        assert {"config", "config_hash", "versions", "git_commit", "runs", "code"} <= set(held)
        assert len(held["runs"]) == 3
        assert held["config_hash"] == parse_config(held["config"]).config_hash()

    # The numbers are the suite report's (aggregate.json), to the last digit.
    found = json.loads((world["suite"] / "aggregate.json").read_text())
    for system, path in paths.items():
        entry = verify(path, world["official"])
        assert entry["tasks"] == TASKS and entry["seeds"] == 3
        assert entry["privileged"] == (system == "oracle")
        for metric in METRICS:
            mine = {k: v.as_dict() for k, v in entry["final"][metric].items()}
            assert mine == found["final"][metric][system]
        by_depth = found["final_task_competence_by_depth"]
        assert set(entry["by_depth"]) == set(by_depth) == {"0", "1", "2"}
        for depth, held in entry["by_depth"].items():
            assert held["tasks"] == by_depth[depth]["tasks"]
            assert held["mean"].as_dict() == by_depth[depth]["systems"][system]["mean"]

    for path in paths.values():
        mark_verified(folder, path)
    html_path = tmp_path / "index.html"
    text = build(folder, tmp_path / "README.md", world["official"], out_html=html_path).text
    section = text.split("## Suite random-test")[1]
    assert SUITE_RANKING_RULE in section
    header = next(line for line in section.splitlines() if line.startswith("| rank |"))
    assert "task competence: IQM of final [95% CI]" in header
    assert "task competence: final at goal depth 2 (1 tasks), mean [95% CI]" in header
    assert "skill competence: mean of final [95% CI]" in header
    uniform = verify(paths["random"], world["official"])["final"]["task_competence"]["IQM"]
    rows = [line for line in section.splitlines() if line.startswith("| 1 | Uniform |")]
    # the ranking part: the names, then the IQM that ranks; the details part: code, tasks,
    # seeds per task, why the track
    assert rows[0].startswith(f"| 1 | Uniform | random | {format_interval(uniform)} |")
    assert rows[1].startswith("| 1 | Uniform | random | built-in | 2 | 3 | no scripted motion; ")
    assert section.index("Privileged") < section.index("| - | Oracle | oracle |")
    assert "No submissions yet." in text.split("## Suite")[0]  # the protocols have none

    page = html_path.read_text()
    assert '<section id="suite-random-test">' in page and SUITE_RANKING_RULE in page
    assert "no suite submission exists yet" not in page
    assert page.count("data:image/png;base64,") == 1  # the suite's performance profile
    assert '<tr class="privileged"><td><span class="badge">privileged</span>' in page
    assert not re.search(r"""(src|href)=["'](?!data:|#)""", page)  # self-contained


def test_varied_scores_give_the_suite_reports_intervals(tmp_path: Path) -> None:
    """Guards the agreement on scores that vary over seeds (the tiny real run's are 0 or 1):
    synthetic records in a suite directory, reported and submitted."""
    official = tmp_path / "configs"
    protocol = {"epochs": EPOCHS, "eval_every": EVERY, "trials_per_epoch": K}
    suite = load_suite(str(_suite_file(official / "suites" / "random-test.yaml", "test", protocol)))
    suite_dir = tmp_path / "suite"
    manifest = {"suite": suite.name, "purpose": suite.purpose, "tasks": {}}
    rng = np.random.default_rng(0)
    for task, config in suite.tasks.items():
        task_dir = fake_run(suite_dir / "tasks" / task, config)
        for path in sorted((task_dir / "raw").glob("*/seed_*.json")):
            records = json.loads(path.read_text())  # the last evaluation drawn per seed
            outcomes = (rng.random(len(config.world.buttons)) < 0.5).astype(float).tolist()
            mean = sum(outcomes) / len(outcomes)
            records["evals"][-1].update(
                task=outcomes, skill=outcomes, task_competence=mean, skill_competence=mean
            )
            path.write_text(json.dumps(records))
        write_summary(RunDir(task_dir), config)
        manifest["tasks"][task] = config.config_hash()
    (suite_dir / "suite.json").write_text(json.dumps(manifest))
    report_suite(suite_dir, Console(file=io.StringIO(), width=200))
    found = json.loads((suite_dir / "aggregate.json").read_text())
    for system in ("random", "oracle"):
        path = submit(suite_dir, system, tmp_path / f"{system}.json", "Synthetic", official)
        entry = verify(path, official)
        for metric in METRICS:
            mine = {k: v.as_dict() for k, v in entry["final"][metric].items()}
            assert mine == found["final"][metric][system]
        iqm = entry["final"]["task_competence"]["IQM"]
        assert iqm.lo < iqm.hi  # a real interval, not one value
        for depth, held in entry["by_depth"].items():
            systems = found["final_task_competence_by_depth"][depth]["systems"]
            assert held["mean"].as_dict() == systems[system]["mean"]


def test_without_suite_entries_the_page_says_none_exists(
    world: dict[str, Path], tmp_path: Path
) -> None:
    folder = tmp_path / "submissions"
    folder.mkdir()
    text = build(
        folder, tmp_path / "README.md", world["official"], out_html=tmp_path / "i.html"
    ).text
    assert "Suite" not in text
    page = (tmp_path / "i.html").read_text()
    assert "official suites (random-test, hard-test, scale); no suite submission exists yet" in page


def _task(data: dict, index: int = 0) -> dict:
    return data["tasks"][TASKS[index]]


def _rehash(task: dict) -> None:
    """A forger's care: the config's hash, and every seed's, made to match the edit."""
    task["config_hash"] = parse_config(task["config"]).config_hash()
    for run in task["runs"]:
        run["config_hash"] = task["config_hash"]


def _longer_protocol(data: dict) -> None:
    _task(data, 1)["config"]["protocol"]["epochs"] = 6
    _rehash(_task(data, 1))


def _other_graph(data: dict) -> None:
    _task(data)["config"]["world"]["schedule"][0]["graph"] = "G1"
    _rehash(_task(data))


def _other_base_seed(data: dict) -> None:
    _task(data)["config"]["seed"] = 7
    _rehash(_task(data))


def _tuned_per_task(data: dict) -> None:
    _task(data, 1)["config"]["systems"]["random"]["actions"] = "reach"
    _rehash(_task(data, 1))


def _copied_seed(data: dict) -> None:
    runs = _task(data)["runs"]
    runs[1] = {**json.loads(json.dumps(runs[0])), "seed_index": 1}


def _with_extra_task(data: dict) -> None:
    data["tasks"]["rand_test_d3_0"] = _task(data)


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        (lambda d: d["tasks"].pop(TASKS[0]), "task rand_test_d1_0 of random-test is missing"),
        (_with_extra_task, "task rand_test_d3_0 is not a task of the official random-test"),
        (_longer_protocol, "task rand_test_d2_0: config differs from the official random-test "),
        (_other_graph, r"task rand_test_d1_0: config differs .* at world\.schedule\.0\.graph"),
        (_other_base_seed, "task rand_test_d1_0: base seed 7"),
        (_tuned_per_task, "task rand_test_d2_0: system 'random' runs with other settings"),
        (lambda d: _task(d)["config"]["protocol"].update(epochs=6), "task rand_test_d1_0: config_"),
        (
            lambda d: _task(d, 1)["runs"][2]["evals"][1]["task"].__setitem__(0, 2),
            "task rand_test_d2_0: seed 2 evals at epoch 2: task is not 6 outcomes of 0/1",
        ),
        (
            lambda d: _task(d)["runs"][0]["train"]["success"][0].__setitem__(0, True),
            "task rand_test_d1_0: seed 0 train.success holds values other than the integers",
        ),
        (_copied_seed, "task rand_test_d1_0: seeds 0 and 1 have identical outcomes"),
        (lambda d: _task(d)["runs"].pop(), "task rand_test_d1_0: 2 seeds; the official"),
        (lambda d: _task(d, 1).pop("versions"), "task rand_test_d2_0: 'versions' is missing"),
        (lambda d: d.update(suite="random-dev"), "suite 'random-dev' is not an official suite"),
        (lambda d: d.update(format=1), "a suite submission is format 3"),
    ],
)
def test_bad_suite_submissions_are_refused(
    world: dict[str, Path], submission: Path, change: Callable[[dict], Any], reason: str
) -> None:
    data = json.loads(submission.read_text())
    change(data)
    submission.write_text(json.dumps(data))
    with pytest.raises(UserError, match=reason) as error:
        verify(submission, world["official"])
    assert str(submission) in str(error.value) and "\n" not in str(error.value)


def test_submitted_numbers_are_refused(world: dict[str, Path], submission: Path) -> None:
    """Guards that a number typed into the file cannot reach the table: a score the
    protocol does not write is an unknown key, a competence that is not the mean of its
    outcomes is refused."""
    data = json.loads(submission.read_text())
    submission.write_text(json.dumps({**data, "final": {"task_competence": {"IQM": 1.0}}}))
    with pytest.raises(UserError, match="unknown key 'final'"):
        verify(submission, world["official"])
    for task in data["tasks"].values():
        for run in task["runs"]:
            for evaluation in run["evals"]:
                evaluation["task_competence"] = 0.123
    submission.write_text(json.dumps(data))
    with pytest.raises(UserError, match="task_competence is not the mean of task"):
        verify(submission, world["official"])


def _drop_task_from_manifest(suite_dir: Path) -> None:
    manifest = json.loads((suite_dir / "suite.json").read_text())
    del manifest["tasks"][TASKS[1]]
    (suite_dir / "suite.json").write_text(json.dumps(manifest))


@pytest.mark.parametrize(
    ("damage", "reason"),
    [
        (_drop_task_from_manifest, "task rand_test_d2_0 of random-test is missing"),
        (lambda d: shutil.rmtree(d / "tasks" / TASKS[0]), "task rand_test_d1_0 has not run"),
        (
            lambda d: (d / "tasks" / TASKS[1] / "raw" / "random" / "seed_001.json").unlink(),
            "task rand_test_d2_0 is unfinished: 2 of 3 seeds of random",
        ),
    ],
)
def test_an_incomplete_suite_run_cannot_be_submitted(
    world: dict[str, Path], tmp_path: Path, damage: Callable[[Path], Any], reason: str
) -> None:
    copy = tmp_path / "copy"
    shutil.copytree(world["suite"], copy, ignore=shutil.ignore_patterns("tb", "ckpt", "plots"))
    damage(copy)
    with pytest.raises(UserError, match=reason) as error:
        submit(copy, "random", tmp_path / "x.json", "Uniform", world["official"])
    assert str(copy) in str(error.value)


def test_the_development_split_is_not_a_leaderboard(world: dict[str, Path], tmp_path: Path) -> None:
    official_only = r"suite 'random-dev' is not an official suite \(official: random-test\)"
    with pytest.raises(UserError, match=official_only):
        submit(world["dev"], "random", tmp_path / "x.json", "Tuned", world["official"])


def test_the_command_line_submits_and_verifies_a_suite(
    world: dict[str, Path],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    # Against the repository's own random-test (ten tasks) the tiny run is two tasks short.
    out = tmp_path / "sub.json.gz"
    assert main(["submit", str(world["suite"]), "--system", "random", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "task rand_test_d1_1 of random-test is missing" in err
    monkeypatch.setattr(leaderboard_schema, "DEFAULT_OFFICIAL_DIR", world["official"])
    argv = ["submit", str(world["suite"]), "--system", "oracle", "--name", "O", "--out", str(out)]
    assert main(argv) == 0
    assert main(["verify", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "ok: O / oracle on suite random-test, 2 tasks x 3 seeds, IQM final task" in printed
