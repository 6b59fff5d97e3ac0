"""Transfer on the leaderboard: a twin-trained entry's final agents evaluated on the robot,
carried in its submission, checked like its records, scored, shown only under the official
calibration, and re-evaluated on the robot by ``verify --rerun``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from test_leaderboard import _rewrite, mark_verified, official  # noqa: F401
from test_report import fake_run, tiny_config

from hgrail_bench.errors import UserError
from hgrail_bench.harness.config import RunConfig
from hgrail_bench.leaderboard import ledger
from hgrail_bench.leaderboard.submissions import build, submit, verify
from hgrail_bench.leaderboard.transfer import KEPT_HEADER, ROBOT_HEADER, official_calibration


def _robot_evaluations(root: Path, config: RunConfig, system: str, lit: int) -> None:
    """Robot evaluations as ``hgrail-bench evaluate --backend robosuite`` stores them: every
    seed lights its first ``lit`` goals on the robot."""
    raw = root / "raw" / system
    goals = len(config.world.buttons)
    for k in range(config.seeds):
        last = json.loads((raw / f"seed_{k:03d}.json").read_text())["evals"][-1]
        outcomes = [1.0] * lit + [0.0] * (goals - lit)
        stored = {
            "system": system,
            "seed_index": k,
            "epoch": config.protocol.epochs,
            "task": outcomes,
            "skill": outcomes,
            "task_competence": lit / goals,
            "skill_competence": lit / goals,
            "trained_on": "kinematic",
            "backend": "robosuite",
            "calibration": official_calibration(),
            "trained_backend_task_competence": last["task_competence"],
            "trained_backend_skill_competence": last["skill_competence"],
        }
        path = root / "evaluations" / "robosuite" / system / f"seed_{k:03d}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(stored))


@pytest.fixture
def scored(tmp_path: Path, official: Path) -> Path:  # noqa: F811
    """An exp1 submission of the oracle with its robot evaluations (3 of 6 goals lit)."""
    config = tiny_config(change=False)
    run = fake_run(tmp_path / "run", config)
    _robot_evaluations(run, config, "oracle", 3)
    return submit(run, "oracle", tmp_path / "oracle.json", "Oracle team", official)


def test_submit_carries_the_robot_evaluations_and_verify_scores_them(
    scored: Path,
    official: Path,  # noqa: F811
) -> None:
    data = json.loads(scored.read_text())
    block = data["transfer"]
    assert block["backend"] == "robosuite" and block["calibration"] == official_calibration()
    assert [seed["seed_index"] for seed in block["seeds"]] == [0, 1, 2]
    transfer = verify(scored, official)["transfer"]
    assert transfer["official"] and transfer["task"]["mean"] == 0.5
    twin = [sum(run["evals"][-1]["task"]) / 6 for run in data["runs"]]
    assert transfer["twin_task"]["mean"] == pytest.approx(sum(twin) / len(twin))
    assert transfer["kept"] == pytest.approx(0.5 / transfer["twin_task"]["mean"])


def test_an_entry_without_robot_evaluations_has_no_transfer_key(
    tmp_path: Path,
    official: Path,  # noqa: F811
) -> None:
    run = fake_run(tmp_path / "run", tiny_config(change=False))
    path = submit(run, "random", tmp_path / "random.json", "Uniform", official)
    assert "transfer" not in json.loads(path.read_text())
    assert "transfer" not in verify(path, official)


def _tamper(seed: int, **fields: Any) -> Any:
    def change(data: dict[str, Any]) -> None:
        data["transfer"]["seeds"][seed].update(fields)

    return change


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        (lambda d: d["transfer"].update(note="x"), "transfer is not a mapping of exactly"),
        (lambda d: d["transfer"].update(backend="kinematic"), "transfer.backend is 'kinematic'"),
        (lambda d: d["transfer"]["seeds"].pop(), "one evaluation per submitted seed (3)"),
        (_tamper(1, nonce=7), "transfer.seeds.1 is not a mapping of exactly"),
        (_tamper(1, seed_index=0), "transfer.seeds.1 is of seed 0, not 1"),
        (_tamper(0, epoch=3), "transfer.seeds.0 is at epoch 3"),
        (_tamper(2, task=[1.0] * 6), "transfer.seeds.2.task_competence is not the mean"),
        (_tamper(2, task=[2.0] * 6, task_competence=2.0), "task is not 6 outcomes of 0/1"),
        (_tamper(0, skill=[True] * 6, skill_competence=1.0), "skill is not 6 outcomes of 0/1"),
    ],
)
def test_a_forged_transfer_block_is_refused_with_its_reason(
    scored: Path,
    official: Path,  # noqa: F811
    change: Any,
    reason: str,
) -> None:
    """Guards the transfer score like the records: nothing in the block that the evaluation
    does not write, one seed per submitted seed, outcomes of the protocol's shape, and
    competences that are their means (an inflated figure is refused, not trusted)."""
    with pytest.raises(UserError, match=reason.replace("(", r"\(").replace(")", r"\)")):
        verify(_rewrite(scored, change), official)


def test_another_calibrations_score_is_named_and_never_ranked_in_the_column(
    tmp_path: Path,
    official: Path,  # noqa: F811
    scored: Path,
) -> None:
    """Guards that transfer scores of different robot calibrations are not mixed: the
    leaderboard shows an entry scored under another one as such, with no number."""
    folder = tmp_path / "submissions"
    folder.mkdir()
    honest = scored.rename(folder / "honest.json")
    other = folder / "other.json"
    data = json.loads(honest.read_text())
    data["name"] = "Other calibration"
    data["transfer"]["calibration"] = "stylus-1999-01-01"
    other.write_text(json.dumps(data))
    assert verify(other, official)["transfer"]["official"] is False
    for path in (honest, other):
        mark_verified(folder, path)
    text = build(folder, tmp_path / "README.md", official).text
    assert ROBOT_HEADER in text and KEPT_HEADER in text
    row = next(line for line in text.splitlines() if "| Other calibration |" in line)
    assert "not scored: calibration stylus-1999-01-01" in row and "0.50 [" not in row
    row = next(line for line in text.splitlines() if "| Oracle team |" in line)
    assert "0.50 [0.50, 0.50]" in row


def test_submit_refuses_robot_evaluations_of_some_seeds_only(
    tmp_path: Path,
    official: Path,  # noqa: F811
) -> None:
    config = tiny_config(change=False)
    run = fake_run(tmp_path / "run", config)
    _robot_evaluations(run, config, "oracle", 3)
    (run / "evaluations" / "robosuite" / "oracle" / "seed_001.json").unlink()
    with pytest.raises(UserError, match="2 of 3 seeds of oracle are evaluated on the robot"):
        submit(run, "oracle", tmp_path / "oracle.json", "Oracle team", official)
    stale = run / "evaluations" / "robosuite" / "oracle" / "seed_000.json"
    stored = json.loads(stale.read_text())
    (run / "evaluations" / "robosuite" / "oracle" / "seed_001.json").write_text(
        json.dumps({**stored, "seed_index": 1, "calibration": "stylus-1999-01-01"})
    )
    with pytest.raises(UserError, match="under robot calibration 'stylus-1999-01-01'"):
        submit(run, "oracle", tmp_path / "oracle.json", "Oracle team", official)


@pytest.mark.robosuite
def test_a_rerun_reevaluates_the_transfer_score_on_the_robot(tmp_path: Path) -> None:
    """A tiny real run, its final agents evaluated on the robot and submitted: a re-run of a
    seed redoes its robot evaluation and passes; a robot outcome edited in the file fails,
    named ``transfer.task``."""
    pytest.importorskip("robosuite")
    import yaml

    from hgrail_bench.harness.config import parse_config
    from hgrail_bench.harness.evaluate import evaluate_run
    from hgrail_bench.harness.runner import run as run_benchmark

    config = parse_config(
        {
            "name": "tiny-transfer",
            "seeds": 2,
            "protocol": {"epochs": 4, "eval_every": 2, "trials_per_epoch": 4, "trial_steps": 15},
            "metrics": {"bootstrap": 200},
            "systems": {"hgrail": {}},
        }
    )
    folder = tmp_path / "configs"
    folder.mkdir()
    for name in ("exp1", "exp2"):
        (folder / f"{name}.yaml").write_text(yaml.safe_dump(config.resolved()))
    run_benchmark(config, tmp_path / "run", workers=1, show_progress=False)
    evaluate_run(tmp_path / "run", "robosuite")
    path = submit(tmp_path / "run", "hgrail", tmp_path / "real.json", "Real", folder)
    assert verify(path, folder, seeds=[1])["rerun"] == {"exp1": [1]}
    line = ledger.read_ledger(ledger.ledger_path(path.parent))[-1]
    assert line["passed"] and "robot evaluation" in line["rule"]["transfer"]

    def flip(data: dict[str, Any]) -> None:
        seed = data["transfer"]["seeds"][0]
        seed["task"][0] = 1.0 - seed["task"][0]
        seed["task_competence"] = float(sum(seed["task"]) / len(seed["task"]))

    with pytest.raises(UserError, match=r"seed 0 does not replicate: outcome transfer\.task"):
        verify(_rewrite(path, flip), folder, seeds=[0])


def test_a_robot_entry_names_its_calibration_and_another_one_is_refused(
    tmp_path: Path,
    official: Path,  # noqa: F811
) -> None:
    """Guards that robot-trained figures of different calibrations are never ranked together:
    ``submit`` records the run's calibration (its manifest's) and ``verify`` refuses one that
    is not the official protocol's, naming both."""
    import yaml

    config = tiny_config(change=False, backend="robosuite")
    (official / "exp1_robot.yaml").write_text(yaml.safe_dump(config.resolved()))
    run = fake_run(tmp_path / "run", config)
    manifest = json.loads((run / "manifest.json").read_text())
    (run / "manifest.json").write_text(
        json.dumps({**manifest, "calibration": official_calibration()})
    )
    path = submit(run, "oracle", tmp_path / "robot.json", "Robot", official)
    data = json.loads(path.read_text())
    assert data["protocol"] == "exp1_robot" and data["calibration"] == official_calibration()
    assert verify(path, official)["protocol"] == "exp1_robot"
    older = _rewrite(path, lambda d: d.update(calibration="fingers-2026-12-13"))
    with pytest.raises(UserError, match="trained under robot calibration 'fingers-2026-12-13'"):
        verify(older, official)
    with pytest.raises(UserError, match="trained under robot calibration None"):
        verify(_rewrite(path, lambda d: d.pop("calibration")), official)


def test_the_fidelity_line_reads_the_bench_of_the_official_calibration_only(
    tmp_path: Path,
) -> None:
    """Guards that the page never shows fidelity figures of another calibration beside the
    transfer scores: the bench's file must name the official one."""
    from hgrail_bench.leaderboard.transfer import fidelity_line

    fidelity = {
        "wrist_gap_mean_m": 0.0072,
        "wrist_gap_max_m": 0.0576,
        "press_agreement": 0.986,
        "twin_presses": 106,
        "robot_presses": 109,
    }
    bench = tmp_path / "bench_robosuite.json"
    bench.write_text(json.dumps({"calibration": official_calibration(), "fidelity": fidelity}))
    line = fidelity_line(bench)
    assert "wrist gap 0.72 cm on average (5.8 cm at most)" in line and "98.6%" in line
    assert "wider" not in line  # a bench of the three families only
    wide = {**fidelity, "press_agreement": 0.977}
    bench.write_text(
        json.dumps({"calibration": official_calibration(), "fidelity": {**fidelity, "wide": wide}})
    )
    assert "four wider families of sequences alone, 97.7%" in fidelity_line(bench)
    bench.write_text(json.dumps({"calibration": "stylus-1999-01-01", "fidelity": fidelity}))
    assert "not measured" in fidelity_line(bench) and "0.72" not in fidelity_line(bench)
