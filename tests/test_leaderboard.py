"""Leaderboard round trip on synthetic records: submit -> verify -> build."""

from __future__ import annotations

import gzip
import json
from pathlib import Path
from typing import Any

import pytest
import yaml

# The fake run directory of the report tests (tests/ is on sys.path under pytest's default
# import mode, as it has no __init__.py).
from test_report import fake_run, tiny_config

from hgrail_bench.cli import main
from hgrail_bench.errors import UserError
from hgrail_bench.leaderboard import build, submit, verify


@pytest.fixture
def official(tmp_path: Path) -> Path:
    """Official configs of the tiny protocol: exp1 stationary, exp2 with a change."""
    folder = tmp_path / "configs"
    folder.mkdir()
    for name, change in (("exp1", False), ("exp2", True)):
        resolved = tiny_config(change=change).resolved()
        (folder / f"{name}.yaml").write_text(yaml.safe_dump(resolved))
    return folder


@pytest.fixture
def submission(tmp_path: Path, official: Path) -> Path:
    run = fake_run(tmp_path / "run", tiny_config())
    return submit(run, "oracle", tmp_path / "oracle.json", "Oracle team", official)


def _rewrite(path: Path, change: Any) -> Path:
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))
    return path


def test_round_trip(tmp_path: Path, official: Path, submission: Path) -> None:
    data = json.loads(submission.read_text())
    assert data["protocol"] == "exp2" and data["format"] == 1 and len(data["runs"]) == 3
    result = verify(submission, official)
    run_summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert result["summary"] == run_summary["systems"]["oracle"]

    folder = tmp_path / "submissions"
    folder.mkdir()
    submission.rename(folder / submission.name)
    submit(tmp_path / "run", "random", folder, "Uniform", official)
    (folder / "README.md").write_text("not a submission")
    out = tmp_path / "README.md"
    text = build(folder, out, official)
    assert out.read_text() == text
    exp2 = text.split("## exp2")[1]
    assert exp2.index("| 1 | Oracle team |") < exp2.index("| 2 | Uniform |")
    assert "drop" in exp2
    assert "No submissions yet." in text.split("## exp2")[0]


def test_submitted_numbers_are_ignored(official: Path, submission: Path) -> None:
    honest = verify(submission, official)["summary"]

    def tamper(data: dict) -> None:
        data["summary"] = {"task_competence": {"final": {"mean": 1.0}}}
        for run in data["runs"]:
            for evaluation in run["evals"]:
                evaluation["task_competence"] = 1.0
                evaluation["skill_competence"] = 1.0

    assert verify(_rewrite(submission, tamper), official)["summary"] == honest


def test_official_metric_settings_are_used(official: Path, tmp_path: Path) -> None:
    # A run with a laxer threshold hashes differently but is still scored at the official 0.9.
    run = fake_run(tmp_path / "lax", tiny_config(metrics={"threshold": 0.1, "bootstrap": 200}))
    path = submit(run, "random", tmp_path / "lax.json", "Lax", official)
    strict = json.loads((tmp_path / "lax" / "summary.json").read_text())["systems"]["random"]
    scored = verify(path, official)["summary"]
    assert scored["task_competence"]["epochs_to_90"] != strict["task_competence"]["epochs_to_90"]


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        (lambda d: d["config"]["protocol"].update(epochs=50), "config_hash"),
        (lambda d: d.update(config_hash="0" * 16), "config_hash"),
        (lambda d: d.update(protocol="exp1"), "differs from the official exp1"),
        (lambda d: d.update(protocol="exp9"), "unknown protocol"),
        (lambda d: d.update(format=2), "format"),
        (lambda d: d["runs"].pop(), "seeds"),
        (lambda d: d["runs"][1].update(seed_index=0), "seed indices"),
        (lambda d: d["runs"][0]["evals"].pop(), "evaluation epochs"),
        (lambda d: d["runs"][0]["evals"][1]["task"].pop(), "task is not 6 outcomes"),
        (lambda d: d["runs"][0]["train"]["success"][3].append(1), "trials"),
        (lambda d: d["runs"][2].update(system="random"), "seed 2 is of system"),
    ],
)
def test_bad_submissions_are_refused(
    official: Path, submission: Path, change: Any, reason: str
) -> None:
    _rewrite(submission, change)
    with pytest.raises(UserError, match=reason) as error:
        verify(submission, official)
    assert str(submission) in str(error.value)


def test_corrupt_file_is_named(official: Path, tmp_path: Path) -> None:
    path = tmp_path / "broken.json"
    path.write_text("{")
    with pytest.raises(UserError, match=r"broken\.json"):
        verify(path, official)


def test_corrupt_gzip_stream_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "subs"
    folder.mkdir()
    valid = gzip.compress(b'{"format": 1}' * 50, mtime=0)
    # The 10-byte gzip header stays valid; the deflate stream after it does not (zlib.error).
    (folder / "broken.json.gz").write_bytes(valid[:10] + b"\xff" * 8 + valid[18:])
    argv = ["leaderboard", "--submissions", str(folder), "--out", str(tmp_path / "board.md")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "broken.json.gz" in err and "error" in err and len(err.splitlines()) == 1


def test_unofficial_run_cannot_be_submitted(tmp_path: Path, official: Path) -> None:
    run = fake_run(tmp_path / "run", tiny_config(seeds=2))
    with pytest.raises(UserError, match="at least 3 seeds"):
        submit(run, "oracle", tmp_path / "x.json", "Too few", official)


def test_without_official_configs_the_protocol_is_unknown(tmp_path: Path, submission: Path) -> None:
    with pytest.raises(UserError, match="unknown protocol"):
        verify(submission, tmp_path / "nowhere")


def test_gzipped_submissions_are_read_and_reproducible(tmp_path: Path, official: Path) -> None:
    run = fake_run(tmp_path / "run", tiny_config())
    folder = tmp_path / "subs"
    folder.mkdir()
    path = submit(run, "oracle", folder, "Zipped", official)
    assert path.name.endswith(".json.gz")
    first = path.read_bytes()
    assert submit(run, "oracle", folder, "Zipped", official).read_bytes() == first
    assert verify(path, official)["system"] == "oracle"
    assert "Zipped" in build(folder, tmp_path / "board.md", official)


def test_the_committed_leaderboard_is_recomputed_from_its_submissions(tmp_path: Path) -> None:
    root = Path(__file__).resolve().parents[1] / "leaderboard"
    if not list((root / "submissions").glob("*.json*")):
        pytest.skip("no committed submissions")
    text = build(root / "submissions", tmp_path / "README.md")
    assert text == (root / "README.md").read_text()
