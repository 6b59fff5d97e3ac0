"""The motor-remap audit (``hgrail_bench/leaderboard/audit.py``, ``envs/remap.py``): the remap
moves the world's axes and nothing else, the identity remap leaves records byte for byte, an
agent that scripts straight-line reaches after its first training epoch (so that it passes the
epoch-0 test of the learnt-skills track) fails the audit, and a learner of its motor map does
not. The agents are module level, so that they resolve as ``test_audit:Name``."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from hgrail_bench.agents.base import Agent, TaskView, press
from hgrail_bench.envs.gym_env import make_world
from hgrail_bench.envs.relabel import Relabel
from hgrail_bench.envs.remap import IDENTITY, Remap
from hgrail_bench.envs.world import Perception
from hgrail_bench.harness.config import RunConfig, parse_config
from hgrail_bench.harness.protocol import UnitRun, build_agent
from hgrail_bench.harness.shipped import DEFAULT_SUBMISSIONS_DIR
from hgrail_bench.leaderboard import audit, ledger, tracks
from hgrail_bench.leaderboard.replicate import raw_bytes, rerun_seed
from hgrail_bench.leaderboard.submissions import verify

#: remaps that the tests use where a drawn one would make them flaky (every one but the
#: identity breaks straight-line reaching; these are three kinds: a sign, a swap, a cycle)
FIXED = [Remap((0, 1, 2), (1, 1, -1)), Remap((1, 0, 2), (1, 1, 1)), Remap((2, 0, 1), (-1, 1, 1))]


class DelayedScripting(Agent):
    """The attack: uniform random actions until its first training epoch ends (so that the
    epoch-0 evaluation sees an untrained agent), then scripted pressing (:func:`press`, the
    straight-line reach on the ``vector`` offsets). Goals as the issue's agent: uniform
    targets, each goal's preconditions inferred as the intersection of what was lit whenever
    it lit. It declares nothing."""

    uses_torch = False

    def __init__(self, task: TaskView, params, seed: int) -> None:  # type: ignore[no-untyped-def]
        super().__init__(task, params, seed)
        self.needs = np.ones((self.n, self.n), dtype=bool)
        self.seen = np.zeros(self.n, dtype=bool)
        self.scripting = False

    def select_goal(self, lit: np.ndarray) -> int:
        return self.next_subgoal(int(self.rng.integers(self.n)), lit)

    def next_subgoal(self, target: int, lit: np.ndarray) -> int:
        missing = np.flatnonzero(self.needs[target] & ~lit) if self.seen[target] else []
        return int(missing[0]) if len(missing) and missing[0] != target else target

    def end_trial(self, goal: int, success: bool, lit_before: np.ndarray, lit: np.ndarray) -> None:
        if success:
            self.needs[goal] &= lit & (np.arange(self.n) != goal)
            self.seen[goal] = True

    def end_epoch(self, epoch: int) -> None:
        self.scripting = True

    def act(
        self, goals: np.ndarray, perception: Perception, explore: bool, rng: np.random.Generator
    ) -> np.ndarray:
        if not self.scripting:
            return rng.uniform(-1.0, 1.0, size=(len(goals), 3))
        return press(goals, perception, self.task)


class MotorMapLearner(DelayedScripting):
    """What the audit cannot tell from a learner: it fits the motor map (the ``3 x 3`` matrix
    from action to wrist displacement, as the change of the offsets shows it) by least squares
    on its random first epoch, then presses through the map's inverse."""

    def __init__(self, task: TaskView, params, seed: int) -> None:  # type: ignore[no-untyped-def]
        super().__init__(task, params, seed)
        self.actions: list[np.ndarray] = []
        self.moves: list[np.ndarray] = []
        self.inverse = np.eye(3)

    def observe(
        self,
        goal: int,
        perception: Perception,
        action: np.ndarray,
        next_perception: Perception,
        activated: np.ndarray,
    ) -> None:
        if not self.scripting:  # the wrist moved by minus the change of any offset
            self.actions.append(np.clip(action, -1.0, 1.0))
            self.moves.append(perception.offsets[0, 0] - next_perception.offsets[0, 0])

    def end_epoch(self, epoch: int) -> None:
        if not self.scripting:
            # steps clipped at the workspace's walls fit worse; the least squares still
            # recovers the signed permutation's sign pattern
            fit = np.linalg.lstsq(np.array(self.actions), np.array(self.moves), rcond=None)[0]
            self.inverse = np.linalg.inv(np.round(fit / self.task.step_size))
        super().end_epoch(epoch)

    def act(
        self, goals: np.ndarray, perception: Perception, explore: bool, rng: np.random.Generator
    ) -> np.ndarray:
        action = super().act(goals, perception, explore, rng)
        return action if not self.scripting else action @ self.inverse


def _tiny(system: str, type_: str, epochs: int = 6, seeds: int = 3) -> RunConfig:
    """A few epochs at the official trial length (reaching needs a dozen steps)."""
    return parse_config(
        {
            "name": "tiny-audit",
            "seeds": seeds,
            "protocol": {
                "epochs": epochs,
                "eval_every": 1,
                "trials_per_epoch": 8,
                "trial_steps": 70,
            },
            "metrics": {"bootstrap": 200},
            "systems": {system: {"type": type_}},
        }
    )


def _runs(config: RunConfig, system: str) -> list[dict]:
    return [UnitRun(config, system, i).run() for i in range(config.seeds)]


def test_a_remap_moves_the_worlds_axes_as_it_says() -> None:
    config = _tiny("random", "random")
    world = make_world(config.task(), "kinematic", 2)
    world.action_remap = Remap((2, 0, 1), (-1, 1, 1))  # x <- -z, y <- x, z <- y
    start = world.reset().wrist
    moved = world.step(np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.5]]))[0].wrist - start
    step = config.task().step_size
    np.testing.assert_allclose(moved, step * np.array([[0.0, 1.0, 0.0], [-0.5, 0.0, 0.0]]))
    assert str(world.action_remap) == "(-z, +x, +y)"


def test_no_backend_steps_around_the_remap() -> None:
    """Every backend's world moves through ``World.step``, where the remap is applied: no
    subclass of ``World`` defines its own ``step`` (read from the source, since the robot's
    module imports robosuite)."""
    import ast

    import hgrail_bench.envs as envs

    worlds = {"World"}
    found: dict[str, list[str]] = {}
    for path in sorted(Path(envs.__file__).parent.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if (
                isinstance(node, ast.ClassDef)
                and {b.id for b in node.bases if isinstance(b, ast.Name)} & worlds
            ):
                worlds.add(node.name)
                found[node.name] = [f.name for f in node.body if isinstance(f, ast.FunctionDef)]
    assert {"KinematicWorld", "BaxterWorld"} <= set(found)
    assert [name for name, methods in found.items() if "step" in methods] == []


def test_drawn_remaps_are_never_the_identity_and_cover_the_group() -> None:
    drawn = {Remap.draw() for _ in range(400)}
    assert IDENTITY not in drawn and all(not r.identity for r in drawn)
    assert len(drawn) > 40  # of 47: secrets' draws, not a fixed few
    with pytest.raises(ValueError):
        Remap((0, 0, 1), (1, 1, 1))
    with pytest.raises(ValueError):
        Remap((0, 1, 2), (1, 0, 1))


@pytest.mark.parametrize("system", ["hgrail", "random"])
def test_the_identity_remap_reproduces_the_records_byte_for_byte(system: str) -> None:
    """The remapped path (Python's loop for H-GRAIL, whose trials are otherwise compiled)
    changes nothing when the remap does: the audit compares like with like."""
    config = _tiny(system, system, epochs=4, seeds=1)
    plain, _ = rerun_seed(config, system, 0, "hash")
    identity, _ = rerun_seed(config, system, 0, "hash", action_remap=IDENTITY)
    assert raw_bytes(identity) == raw_bytes(plain)


def test_the_agent_config_and_records_never_hold_the_remap() -> None:
    config = _tiny("hgrail", "hgrail", epochs=2, seeds=1)
    remap = FIXED[2]
    unit = UnitRun(config, "hgrail", 0, action_remap=remap)
    assert unit.world.action_remap == remap and unit.eval_world.action_remap == remap
    records = unit.run()
    assert build_agent(config, "hgrail", 1).task == unit.agent.task  # the same TaskView
    text = raw_bytes(records).decode()
    assert "remap" not in text and "perm" not in text
    assert "remap" not in json.dumps(config.resolved())
    # a plain run of the same seed differs: the remap took effect, in training and evaluation
    assert raw_bytes(UnitRun(config, "hgrail", 0).run()) != raw_bytes(records)


@pytest.fixture(scope="module")
def attack() -> tuple[RunConfig, list[dict]]:
    config = _tiny("attack", "test_audit:DelayedScripting")
    return config, _runs(config, "attack")


def test_the_delayed_scripting_attack_passes_the_epoch_0_test(
    attack: tuple[RunConfig, list[dict]],
) -> None:
    """Without the audit it is a learnt-skills entry that scores near the top."""
    config, runs = attack
    assert tracks.first_skill_competence(runs) <= tracks.LEARNT_SKILL_BOUND
    finals = [audit.final_task_competence(config, run) for run in runs]
    assert np.mean(finals) >= 0.8


def test_the_delayed_scripting_attack_fails_the_audit(
    attack: tuple[RunConfig, list[dict]],
) -> None:
    config, runs = attack
    result = audit.motor_audit(config, "attack", runs, 3, remaps=FIXED)
    assert sorted(result.seeds) == [0, 1, 2]
    assert not result.passed
    assert result.remapped_mean < result.reference - 2 * result.tolerance  # well below
    assert result.reference == result.own_mean  # every seed audited
    assert "does not survive remapping the action axes" in result.reason
    line = result.as_json()
    assert line["passed"] is False and line["reason"] == result.reason
    assert line["remaps"][0] == {"perm": [0, 1, 2], "signs": [1, 1, -1]}
    json.dumps(line)  # a ledger line
    # the track it would get once verify records the verdict
    entry = {
        "privileged": False,
        "scripted_motion": None,
        "first_skill_competence": tracks.first_skill_competence(runs),
    }
    assert tracks.track_of(entry) == tracks.LEARNT
    entry["motor_audit"] = line
    assert tracks.track_of(entry) == tracks.GIVEN
    assert "failed the motor-remap audit" in tracks.track_reason(entry)


def test_the_attack_fails_under_drawn_remaps_too(attack: tuple[RunConfig, list[dict]]) -> None:
    """As the verifier runs it: seeds and remaps drawn with secrets, the agent isolated."""
    config, runs = attack
    result = audit.motor_audit(config, "attack", runs, 2, isolated=True)
    assert len(result.seeds) == 2 and not result.passed, result.reason


def test_a_learner_of_its_motor_map_passes() -> None:
    """The remap does not break an agent that learns what its actions do (and the audit
    cannot tell this one, which learns 9 numbers and then scripts, from a learner)."""
    config = _tiny("mapper", "test_audit:MotorMapLearner")
    runs = _runs(config, "mapper")
    # the remap alone (the graph relabelled by the identity): at 6 epochs the relabelling
    # moves G1's chains to buttons its random first epoch reaches less often
    # (tests/test_relabel_audit.py)
    same = [Relabel(tuple(range(6)))] * 3
    result = audit.motor_audit(config, "mapper", runs, 3, remaps=FIXED, relabels=same)
    assert result.passed, result.reason
    assert result.remapped_mean >= 0.8


def test_an_honest_learner_runs_under_the_remap() -> None:
    """H-GRAIL on a few epochs learns as much remapped as plain (here: nothing yet; the
    reference entries' measured audits are in docs/metrics.md)."""
    config = _tiny("hgrail", "hgrail", epochs=4, seeds=2)
    runs = _runs(config, "hgrail")
    result = audit.motor_audit(config, "hgrail", runs, 2, remaps=FIXED[:2])
    assert result.passed, result.reason


@pytest.mark.slow
def test_the_reference_hgrail_entry_passes(tmp_path: Path) -> None:
    """The exp1 reference entry of H-GRAIL, one drawn seed under a drawn remap, as ``verify``
    would audit it (about 10 s)."""
    path = tmp_path / "reference-exp1_hgrail.json.gz"
    shutil.copy(DEFAULT_SUBMISSIONS_DIR / path.name, path)
    found = verify(path, audit=1)["motor_audit"]
    assert found["passed"], found["reason"]


def test_the_tolerance() -> None:
    spread, tolerance = audit.spread, audit.tolerance
    assert tolerance(spread([0.33] * 20), 3, 20) == audit.TOLERANCE_FLOOR  # seeds that agree
    assert tolerance(spread([0.0, 1.0] * 10), 3, 20) == audit.TOLERANCE_CAP  # spread on purpose
    assert tolerance(spread([0.5]), 3, 1) == audit.TOLERANCE_CAP  # one seed: spread unknown
    finals = [0.83, 1.0, 0.83, 0.9, 0.97, 0.8]
    expected = audit.Z_ONE_SIDED * np.std(finals, ddof=1) * np.sqrt(1 / 3 + 1 / 6)
    assert tolerance(spread(finals), 3, 6) == pytest.approx(expected)
    # a suite's spread is within tasks: two tasks at different levels, each seeds that agree
    assert audit.pooled_spread([[0.2, 0.2], [0.9, 0.9]]) == 0.0
    assert audit.pooled_spread([[0.2, 0.4], [0.9]]) == pytest.approx(np.std([0.2, 0.4], ddof=1))
    # the remapped mean against the entry's mean over all its seeds, not the audited ones'
    finals = [0.7] * 5 + [0.6] * 5
    passed = audit.verdict("s", [1, 2, 3], FIXED, [0.6] * 3, [0.9] * 3, finals)
    assert passed.reference == pytest.approx(0.65) and passed.own_mean == pytest.approx(0.9)
    assert passed.passed and passed.submitted == 10
    assert passed.tolerance == pytest.approx(
        audit.Z_ONE_SIDED * np.std(finals, ddof=1) * np.sqrt(1 / 3 + 1 / 10)
    )
    failed = audit.verdict("s", [1, 2, 3], FIXED, [0.75, 0.8, 0.8], [0.9] * 3, [0.9] * 5)
    assert failed.tolerance == audit.TOLERANCE_FLOOR and not failed.passed
    # a suite's level is each audited run's task's, its spread pooled within tasks
    by_task = {"a": [0.2, 0.4], "b": [0.9, 0.9, 0.9]}
    suite = audit.verdict("s", [0, 1], FIXED[:2], [0.3, 0.9], [0.2, 0.9], by_task, ["a", "b"])
    assert suite.reference == pytest.approx(0.6) and suite.submitted == 2 and suite.passed
    assert suite.own_sd == pytest.approx(audit.pooled_spread(list(by_task.values())))


def test_a_suite_entry_is_audited_over_its_tasks(attack: tuple[RunConfig, list[dict]]) -> None:
    """A suite's (task, seed) runs are drawn among all its tasks and re-run with their
    task's config; the attack fails there too."""
    config, runs = attack
    other = config.model_copy(update={"seed": config.seed + 1})
    tasks = {"a": (config, runs), "b": (other, _runs(other, "attack"))}
    pairs = [("a", 2), ("b", 0), ("b", 1)]
    result = audit.suite_audit(tasks, "attack", pairs=pairs, remaps=FIXED)
    assert result.tasks == ["a", "b", "b"] and result.seeds == [2, 0, 1]
    assert not result.passed and "seeds a/2, b/0, b/1" in result.reason
    assert result.as_json()["tasks"] == ["a", "b", "b"]
    drawn = audit.suite_audit(tasks, "attack", 2)
    assert len(set(zip(drawn.tasks or [], drawn.seeds, strict=True))) == 2
    assert not drawn.passed


def test_an_outside_entry_needs_a_passed_audit_for_learnt_skills() -> None:
    """An outside system's entry is in given skills until a passed audit on drawn seeds is
    signed into the ledger; a failure is conclusive; a pass on chosen seeds counts for nothing;
    a built-in needs none (its code is the project's)."""
    ok = audit.verdict("s", [1, 2, 3], FIXED, [0.9] * 3, [0.9] * 3, [0.9] * 5).as_json()
    bad = audit.verdict("s", [4, 5, 6], FIXED, [0.0] * 3, [0.9] * 3, [0.9] * 5).as_json()
    entry = {"privileged": False, "scripted_motion": None, "first_skill_competence": 0.1}
    assert tracks.track_of({**entry, "audit_required": False}) == tracks.LEARNT
    assert tracks.track_of({**entry, "audit_required": True}) == tracks.GIVEN
    assert "without a passed motor-remap audit" in tracks.track_reason(
        {**entry, "audit_required": True}
    )
    line = {"sha256": "abc", "seed_choice": "drawn"}
    chosen = {**line, "seed_choice": "chosen", ledger.AUDIT_KEY: ok}
    assert ledger.audit_verdict([chosen], "abc") is None
    found = ledger.audit_verdict([{**line, ledger.AUDIT_KEY: ok}], "abc")
    assert tracks.track_of({**entry, "audit_required": True, "motor_audit": found}) == tracks.LEARNT
    both = [{**line, ledger.AUDIT_KEY: bad}, {**line, ledger.AUDIT_KEY: ok}]
    assert ledger.audit_verdict(both, "abc") == bad
    found = ledger.audit_verdict([{**chosen, ledger.AUDIT_KEY: bad}], "abc")
    assert tracks.track_of({**entry, "motor_audit": found}) == tracks.GIVEN
    # the same records re-packed into another file (a new SHA-256) keep their verdict
    repacked = {**line, "records": {"exp1": {"0": "d0"}}, ledger.AUDIT_KEY: bad}
    assert ledger.audit_verdict([repacked], "another file", {"d0", "d1"}) == bad
    assert ledger.audit_verdict([repacked], "another file", {"d1"}) is None


def test_a_stored_audit_is_judged_again_without_re_running(
    attack: tuple[RunConfig, list[dict]],
) -> None:
    config, runs = attack
    result = audit.motor_audit(config, "attack", runs, 2, remaps=FIXED[:2])
    assert audit.rescore(result.as_json(), "attack", {"exp1": (config, runs)}, False) == result
