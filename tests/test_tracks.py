"""Leaderboard tracks (``hgrail_bench/leaderboard/tracks.py``): an agent handed competent motion is
put in the given-skills track from its records even when it declares nothing, every reference
learner is in the learnt-skills track, ``check-agent`` names the track, and a deterministic
agent is told what to do. The agents here are module level, so that they resolve as
``test_tracks:Name``."""

from __future__ import annotations

import gzip
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from test_leaderboard import mark_verified

from hgrail_bench.agents.base import Agent, reach
from hgrail_bench.cli.main import main
from hgrail_bench.envs.world import Perception
from hgrail_bench.errors import UserError
from hgrail_bench.harness.config import RunConfig, parse_config
from hgrail_bench.harness.runner import run as run_benchmark
from hgrail_bench.leaderboard import tracks
from hgrail_bench.leaderboard.agent_checker import track_report
from hgrail_bench.leaderboard.submissions import (
    DEFAULT_SUBMISSIONS_DIR,
    build,
    markdown_tables,
    protocol_depths,
    submit,
    table_columns,
    verify,
)


class UndeclaredPressing(Agent):
    """The issue's agent, written again: uniform targets, straight-line reaching on the
    ``vector`` offsets, and each goal's preconditions inferred as the intersection of what was
    lit whenever it lit. It learns no motion and declares nothing about it."""

    def __init__(self, task, params, seed) -> None:  # type: ignore[no-untyped-def]
        super().__init__(task, params, seed)
        self.needs = np.ones((self.n, self.n), dtype=bool)
        self.seen = np.zeros(self.n, dtype=bool)

    def select_goal(self, lit: np.ndarray) -> int:
        return self.next_subgoal(int(self.rng.integers(self.n)), lit)

    def next_subgoal(self, target: int, lit: np.ndarray) -> int:
        missing = np.flatnonzero(self.needs[target] & ~lit) if self.seen[target] else []
        return int(missing[0]) if len(missing) and missing[0] != target else target

    def end_trial(self, goal: int, success: bool, lit_before: np.ndarray, lit: np.ndarray) -> None:
        if success:
            self.needs[goal] &= lit & (np.arange(self.n) != goal)
            self.seen[goal] = True

    def act(
        self, goals: np.ndarray, perception: Perception, explore: bool, rng: np.random.Generator
    ) -> np.ndarray:
        return reach(perception.offsets[np.arange(len(goals)), goals], self.task.step_size)


class RoundRobinPressing(UndeclaredPressing):
    """The same, drawing nothing from its seed: every seed gives the same records."""

    def select_goal(self, lit: np.ndarray) -> int:
        unlit = np.flatnonzero(~lit)
        return self.next_subgoal(int(unlit[0]) if len(unlit) else 0, lit)


def _tiny(system: str, type_: str) -> RunConfig:
    """Two seeds of two epochs at the official trial length (reaching needs a dozen steps)."""
    return parse_config(
        {
            "name": "tiny-tracks",
            "seeds": 2,
            "protocol": {"epochs": 2, "eval_every": 1, "trials_per_epoch": 8, "trial_steps": 70},
            "metrics": {"bootstrap": 200},
            "systems": {system: {"type": type_}},
        }
    )


def _official(tmp_path: Path, config: RunConfig) -> Path:
    folder = tmp_path / "configs"
    folder.mkdir()
    for name in ("exp1", "exp2"):
        (folder / f"{name}.yaml").write_text(yaml.safe_dump(config.resolved()))
    return folder


def test_a_scripted_agent_that_declares_nothing_lands_in_given_skills(tmp_path: Path) -> None:
    config = _tiny("pressing", "test_tracks:UndeclaredPressing")
    official = _official(tmp_path, config)
    run_benchmark(config, tmp_path / "run", workers=1, show_progress=False)
    path = submit(tmp_path / "run", "pressing", tmp_path / "pressing.json", "Pressing", official)
    entry = verify(path, official)
    assert entry["scripted_motion"] is None  # an import path is never imported to read it
    assert entry["first_skill_competence"] > tracks.LEARNT_SKILL_BOUND
    assert tracks.track_of(entry) == tracks.GIVEN
    columns = table_columns(False, protocol_depths([entry]))
    text = "\n".join(markdown_tables([entry], columns, "exp1"))
    assert "### Given skills (exp1)" in text and "### Learnt skills" not in text
    assert "Ranked by the mean over seeds of the task-competence AUC" in text


@pytest.fixture(scope="module")
def figures() -> list[tuple[str, str, float, tracks.Track]]:
    """Every committed reference submission's figure and track, read once (nothing re-run)."""
    return tracks.reference_figures(DEFAULT_SUBMISSIONS_DIR)


def test_every_reference_learner_lands_in_learnt_skills(
    figures: list[tuple[str, str, float, tracks.Track]],
) -> None:
    """Read from the committed records: a learner (no privilege, no scripted motion declared)
    is in learnt skills, the oracle in privileged, the scripted references in given skills."""
    learners = given = 0
    for name, system, first, track in figures:
        found = tracks.declared(system)
        if found.privileged:
            assert track == tracks.PRIVILEGED, name
        elif found.scripted_motion:
            given += 1
            assert track == tracks.GIVEN, name
        else:
            learners += 1
            assert track == tracks.LEARNT, f"{name}: epoch-0 skill competence {first:.3f}"
    assert learners >= 15 and given >= 3


def test_the_bound_is_randoms_reference_figure_plus_the_margin(
    figures: list[tuple[str, str, float, tracks.Track]],
) -> None:
    """The bound was set on the six-button world's random references; random in the generated
    worlds (the scale suite) stays within a tenth of the margin of that figure, far below the
    bound."""
    six = [f for name, system, f, _ in figures if system == "random" and "scale" not in name]
    generated = [f for name, system, f, _ in figures if system == "random" and "scale" in name]
    assert len(six) >= 2 and generated
    assert max(six) == pytest.approx(tracks.UNTRAINED_SKILL_COMPETENCE)
    assert tracks.LEARNT_SKILL_BOUND == pytest.approx(max(six) + tracks.UNTRAINED_MARGIN)
    assert max(generated) <= tracks.UNTRAINED_SKILL_COMPETENCE + tracks.UNTRAINED_MARGIN / 10


@pytest.mark.parametrize(
    ("protocol", "outcomes", "tail"),
    [("exp1", 120, 1.8e-13), ("exp2", 120, 1.8e-13), ("exp1_robot", 30, 8.5e-05)],
)
def test_chance_does_not_pass_the_bound_on_any_protocol(
    protocol: str, outcomes: int, tail: float
) -> None:
    """The figures of docs/metrics.md's table: each official protocol's outcomes at epoch 0
    (seeds x goals of its config), and the chance that an untrained rate of 0.05 passes the
    bound over that many (the binomial tail)."""
    from scipy.stats import binom

    from hgrail_bench.leaderboard.schema import official_configs

    config = official_configs()[protocol]
    assert config.seeds * len(config.world.buttons) == outcomes
    passing = int(tracks.LEARNT_SKILL_BOUND * outcomes) + 1
    assert float(binom.sf(passing - 1, outcomes, 0.05)) == pytest.approx(tail, rel=0.05)


@pytest.mark.parametrize(
    ("system", "track"),
    [
        ("random", "learnt skills"),
        ("infer_scripted", "given skills"),
        ("test_tracks:UndeclaredPressing", "given skills"),
        ("oracle", "privileged"),
    ],
)
def test_check_agent_names_the_track(system: str, track: str) -> None:
    lines = track_report(system)
    assert lines[-1].startswith(f"track: the leaderboard will put it in {track} (")
    assert not any(line.startswith("seeds:") for line in lines)


def test_check_agent_says_an_outside_learner_needs_the_audit() -> None:
    """An outside system that would be in learnt skills is told that the track is the
    motor-remap audit's to grant; a built-in is not."""
    (last,) = track_report("hgrail_bench.agents.baselines:RandomAgent")[-1:]
    assert last.startswith("track: the leaderboard will put it in learnt skills (")
    assert "once a listed verifier's motor-remap audit passes" in last
    assert "motor-remap" not in track_report("random")[-1]


def test_check_agent_command_prints_the_track(capsys: pytest.CaptureFixture[str]) -> None:
    main(["check-agent", "random_scripted"])
    out = capsys.readouterr().out
    assert "track: declares scripted motion: yes; perception: vector (d, s, offsets)" in out
    assert "track: the leaderboard will put it in given skills" in out


def test_a_deterministic_agent_is_told_what_to_do(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    system, spec = "robin", "test_tracks:RoundRobinPressing"
    said = [line for line in track_report(spec) if line.startswith("seeds:")]
    assert len(said) == 1 and "identical records" in said[0] and "self.rng" in said[0]
    config = _tiny(system, spec)
    official = _official(tmp_path, config)
    run_benchmark(config, tmp_path / "run", workers=1, show_progress=False)
    with pytest.raises(UserError, match="seeds 0 and 1 have identical records") as refused:
        submit(tmp_path / "run", system, tmp_path / "robin.json", "Robin", official)
    assert "\n" not in str(refused.value) and "self.rng" in str(refused.value)
    assert not (tmp_path / "robin.json").exists()


def test_tables_per_track_on_a_folder_of_submissions(tmp_path: Path) -> None:
    """The leaderboard path: reference files in a folder, marked re-run, built into one table
    per (protocol, track) with the track columns and the open problems, Markdown and page."""
    folder = tmp_path / "submissions"
    folder.mkdir()
    for name in ("reference-exp1_random", "reference-exp1_oracle"):
        path = folder / f"{name}.json.gz"
        shutil.copy(DEFAULT_SUBMISSIONS_DIR / path.name, path)
        data = json.loads(gzip.decompress(path.read_bytes()))
        mark_verified(folder, path, seeds=data["config"]["seeds"])
    out = build(folder, tmp_path / "README.md", out_html=tmp_path / "index.html")
    text = out.text
    assert "### Learnt skills (exp1)" in text and "### Privileged (exp1)" in text
    assert "skill competence at epoch 0 (before training, measured)" in text
    assert "Open problems (learnt skills): no entry reaches 0.9" in text
    page = (tmp_path / "index.html").read_text()
    assert ">Learnt skills</h3>" in page and "Open problems (learnt skills)" in page
