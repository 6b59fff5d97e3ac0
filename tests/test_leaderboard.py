"""Leaderboard: submit -> verify -> build on synthetic records, every tampering case refused,
and re-runs that must reproduce a submission (outcomes exactly, diagnostics within the
tolerance)."""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path
from typing import Any

import pytest
import yaml
from test_report import fake_run, tiny_config

# The fake run directory of the report tests (tests/ is on sys.path under pytest's default
# import mode, as it has no __init__.py).
from verifier_support import trust_test_verifier

from hgrail_bench.cli.main import main
from hgrail_bench.errors import UserError
from hgrail_bench.harness.config import RunConfig, parse_config
from hgrail_bench.harness.runner import run as run_benchmark
from hgrail_bench.leaderboard import ledger, signing
from hgrail_bench.leaderboard.submissions import build, submit, verify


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


def mark_verified(folder: Path, path: Path, seeds: int = 2) -> None:
    """A ledger line saying the file's seeds re-ran (the synthetic records here cannot be
    re-run: the ranking, not the re-run, is under test)."""
    data = json.loads(
        gzip.decompress(path.read_bytes()) if path.suffix == ".gz" else path.read_text()
    )
    parts = list(data["tasks"]) if "tasks" in data else [data["protocol"]]
    line = {
        "sha256": ledger.file_digest(path),
        "passed": True,
        "when": "2026-01-01T00:00:00",
        "seed_choice": "drawn",
        "seeds": {part: list(range(seeds)) for part in parts},
    }
    key = signing.load_private_key()
    assert key is not None
    trust_test_verifier(folder)
    ledger.append(ledger.ledger_path(folder), signing.sign(line, key))


def _rewrite(path: Path, change: Any) -> Path:
    data = json.loads(path.read_text())
    change(data)
    path.write_text(json.dumps(data))
    return path


def test_round_trip(tmp_path: Path, official: Path, submission: Path) -> None:
    data = json.loads(submission.read_text())
    assert data["protocol"] == "exp2" and data["format"] == 3 and len(data["runs"]) == 3
    assert "versions" in data and "git_commit" in data  # from the run's manifest.json
    result = verify(submission, official)
    assert result["privileged"] and not result["legacy"]
    run_summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert result["summary"] == run_summary["systems"]["oracle"]

    folder = tmp_path / "submissions"
    folder.mkdir()
    submission.rename(folder / submission.name)
    uniform = submit(tmp_path / "run", "random", folder, "Uniform", official)
    (folder / "README.md").write_text("not a submission")
    out = tmp_path / "README.md"
    unverified = build(folder, out, official).text
    assert "Not verified" in unverified and "| 1 |" not in unverified  # nothing re-run: no rank
    for path in (folder / submission.name, uniform):
        mark_verified(folder, path)
    text = build(folder, out, official).text
    assert out.read_text() == text
    exp2 = text.split("## exp2")[1]
    # The oracle is told the graph: listed apart, after the ranked learners.
    assert exp2.index("| 1 | Uniform |") < exp2.index("Privileged") < exp2.index("| - | Oracle")
    assert "drop" in exp2
    assert "No submissions yet." in text.split("## exp2")[0]


def test_submitted_numbers_never_reach_the_table(official: Path, submission: Path) -> None:
    """Guards that scores typed into the file are refused (an unknown key, competences that
    are not the means of the outcomes), and the scores are the records' own."""
    honest = verify(submission, official)["summary"]
    data = json.loads(submission.read_text())
    assert (
        honest
        == json.loads((submission.parent / "run" / "summary.json").read_text())["systems"]["oracle"]
    )
    _rewrite(submission, lambda d: d.update(summary={"task_competence": 1.0}))
    with pytest.raises(UserError, match="unknown key 'summary'"):
        verify(submission, official)
    for run in data["runs"]:
        for evaluation in run["evals"]:
            evaluation["skill_competence"] = 0.123
    submission.write_text(json.dumps(data))
    with pytest.raises(UserError, match="skill_competence is not the mean of skill"):
        verify(submission, official)


def test_official_metric_settings_are_used(official: Path, tmp_path: Path) -> None:
    # A run with a laxer threshold hashes differently but is still scored at the official 0.9.
    run = fake_run(tmp_path / "lax", tiny_config(metrics={"threshold": 0.1, "bootstrap": 200}))
    path = submit(run, "random", tmp_path / "lax.json", "Lax", official)
    strict = json.loads((tmp_path / "lax" / "summary.json").read_text())["systems"]["random"]
    scored = verify(path, official)["summary"]
    assert scored["task_competence"]["epochs_to_90"] != strict["task_competence"]["epochs_to_90"]


def _copy_best_seed(data: dict) -> None:
    """The best seed's records copied to every seed and renumbered."""
    best = max(data["runs"], key=lambda r: r["evals"][-1]["task_competence"])
    data["runs"] = [{**json.loads(json.dumps(best)), "seed_index": k} for k in range(3)]


def _shop_for_a_seed(data: dict) -> None:
    """Another base seed (a lucky draw of seeds), with the hash recomputed to match."""
    data["config"]["seed"] = 7
    data["config_hash"] = parse_config(data["config"]).config_hash()
    for run in data["runs"]:
        run["config_hash"] = data["config_hash"]


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        (lambda d: d["config"]["protocol"].update(epochs=50), "config_hash"),
        (lambda d: d.update(config_hash="0" * 16), "config_hash"),
        (lambda d: d.update(protocol="exp1"), "differs from the official exp1"),
        (lambda d: d.update(protocol="exp9"), "unknown protocol"),
        (lambda d: d.update(format=4), "format"),
        (lambda d: d["runs"].pop(), "seeds"),
        (lambda d: d["runs"][1].update(seed_index=0), "seed indices"),
        (lambda d: d["runs"][0]["evals"].pop(), "evaluation epochs"),
        (lambda d: d["runs"][0]["evals"][1]["task"].pop(), "task is not 6 outcomes"),
        (lambda d: d["runs"][0]["train"]["success"][3].append(1), "trials"),
        (lambda d: d["runs"][2].update(system="random"), "seed 2 is of system"),
        # the tampering cases of issue 8
        (_copy_best_seed, "identical outcomes"),
        (_shop_for_a_seed, "base seed 7"),
        (lambda d: d["runs"][1].update(config_hash="0" * 16), "seed 1 was run under config"),
        (lambda d: d["runs"][1].update(type="random"), "seed 1 is of type 'random'"),
        (lambda d: d["runs"][0]["evals"][2]["scalars"].update(x=math.nan), "x is not finite"),
        (lambda d: d["runs"][0]["train"]["goal"][1].__setitem__(0, 6), "goal indices 0..5"),
        (lambda d: d["runs"][0]["train"]["target"][1].__setitem__(0, -1), "goal indices"),
        (lambda d: d["runs"][0]["train"]["success"][1].__setitem__(0, True), "integers 0/1"),
        (lambda d: d["runs"][0]["evals"][1]["task"].__setitem__(0, True), "outcomes of 0/1"),
        (lambda d: d["runs"][0]["train"]["steps"][1].__setitem__(0, 0), "integers 1..70"),
        (lambda d: d["runs"][0]["train"]["steps"][1].__setitem__(0, 3.0), "integers 1..70"),
        (lambda d: d["runs"][0]["evals"][1].update(task_lit_order=[[9]] * 6), "goal indices"),
        (lambda d: d["runs"][0]["evals"][1].update(task_lit_order=[[0, 0]] * 6), "twice"),
        (lambda d: d.update(format=2, versions=None), "versions"),
    ],
)
def test_bad_submissions_are_refused(
    official: Path, submission: Path, change: Any, reason: str
) -> None:
    _rewrite(submission, change)
    with pytest.raises(UserError, match=reason) as error:
        verify(submission, official)
    assert str(submission) in str(error.value)


def test_a_relabelled_oracle_is_still_ranked_apart(tmp_path: Path, official: Path) -> None:
    config = tiny_config(systems={"my_method": {"type": "oracle"}, "random": {}})
    run = fake_run(tmp_path / "run", config)
    folder = tmp_path / "subs"
    folder.mkdir()
    for path in (
        submit(run, "my_method", folder, "Mine", official),
        submit(run, "random", folder, "Uniform", official),
    ):
        mark_verified(folder, path)
    exp2 = build(folder, tmp_path / "board.md", official).text.split("\n## exp2")[1]
    assert "| 1 | Uniform |" in exp2
    assert exp2.index("### Privileged") < exp2.index("| - | Mine | my\\_method |")


def test_corrupt_file_is_named(official: Path, tmp_path: Path) -> None:
    path = tmp_path / "broken.json"
    path.write_text("{")
    with pytest.raises(UserError, match=r"broken\.json"):
        verify(path, official)


def test_gzip_with_a_corrupt_body_is_one_line_and_exit_2(
    tmp_path: Path, submission: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = bytearray(gzip.compress(submission.read_bytes(), mtime=0))
    data[30:40] = b"\xff" * 10  # the header stays valid; the deflate stream does not
    path = tmp_path / "corrupt.json.gz"
    path.write_bytes(bytes(data))
    assert main(["verify", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "corrupt.json.gz" in err and "not a readable file" in err


def test_a_legacy_submission_is_accepted_and_marked(official: Path, submission: Path) -> None:
    _rewrite(submission, lambda d: [d.update(format=1), d.pop("versions"), d.pop("git_commit")])
    assert verify(submission, official)["legacy"]


def test_corrupt_gzip_stream_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = tmp_path / "subs"
    folder.mkdir()
    valid = gzip.compress(b'{"format": 1}' * 50, mtime=0)
    # The 10-byte gzip header stays valid; the deflate stream after it does not (zlib.error).
    (folder / "broken.json.gz").write_bytes(valid[:10] + b"\xff" * 8 + valid[18:])
    argv = ["leaderboard", "--submissions", str(folder), "--out", str(tmp_path / "board.md")]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "refused broken.json.gz: not a readable file" in err and "Traceback" not in err
    assert err.splitlines()[-1].endswith(
        "error: 1 submissions refused (listed in " + argv[-1] + ")"
    )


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
    assert "Zipped" in build(folder, tmp_path / "board.md", official).text


@pytest.fixture
def real_submission(tmp_path: Path) -> tuple[Path, Path]:
    """A real run of H-GRAIL at a tiny budget under a tiny official protocol, submitted."""
    data = {
        "name": "tiny-real",
        "seeds": 3,
        "protocol": {"epochs": 4, "eval_every": 2, "trials_per_epoch": 4, "trial_steps": 15},
        "metrics": {"bootstrap": 200},
        "systems": {"hgrail": {}},
    }
    config = parse_config(data)
    folder = tmp_path / "configs"
    folder.mkdir()
    for name in ("exp1", "exp2"):
        (folder / f"{name}.yaml").write_text(yaml.safe_dump(config.resolved()))
    run_benchmark(config, tmp_path / "run", workers=1, show_progress=False)
    return submit(tmp_path / "run", "hgrail", tmp_path / "real.json", "Real", folder), folder


def test_rerun_reproduces_an_honest_submission(real_submission: tuple[Path, Path]) -> None:
    """Guards that re-running drawn seeds at the recorded config reproduces them, and that
    each re-run is a passing line of the ledger beside the file."""
    path, official = real_submission
    assert len(verify(path, official, rerun=2)["rerun"]["exp1"]) == 2
    assert verify(path, official, seeds=[0, 2])["rerun"] == {"exp1": [0, 2]}
    lines = ledger.read_ledger(ledger.ledger_path(path.parent))
    assert [line["passed"] for line in lines] == [True, True]
    assert {line["sha256"] for line in lines} == {ledger.file_digest(path)}


def test_rerun_refuses_edited_records(real_submission: tuple[Path, Path]) -> None:
    """Guards that an edit the cheap checks cannot see (a plausible number changed in every
    seed) is caught by re-running."""
    path, official = real_submission

    def nudge(data: dict) -> None:
        for run in data["runs"]:
            run["evals"][-1]["scalars"]["values/red"] += 0.01

    _rewrite(path, nudge)
    verify(path, official)  # passes the cheap checks
    with pytest.raises(UserError, match=r"does not replicate: diagnostic evals\.2\.scalars"):
        verify(path, official, rerun=2)
    failed = ledger.read_ledger(ledger.ledger_path(path.parent))[-1]
    assert not failed["passed"] and "values/red" in failed["reason"]


def test_rerun_of_a_legacy_submission_recorded_before_a_parameter_existed(
    real_submission: tuple[Path, Path],
) -> None:
    """Guards legacy re-runs: a format-1 submission whose config predates a parameter (as the
    reference ones predate ``trial_cost``) and whose records predate the executed chains
    re-runs to its records on the fields it has, under its own config hash."""
    path, official = real_submission

    def make_legacy(data: dict) -> None:
        data.update(format=1)
        del data["versions"], data["git_commit"]
        del data["config"]["systems"]["hgrail"]["trial_cost"]
        data["config_hash"] = RunConfig.model_validate(data["config"]).config_hash()
        for run in data["runs"]:
            run["config_hash"] = data["config_hash"]
            for evaluation in run["evals"]:
                del evaluation["task_subgoals"], evaluation["task_lit_order"]

    _rewrite(path, make_legacy)
    assert verify(path, official, rerun=3)["rerun"] == {"exp1": [0, 1, 2]}


REFERENCE = Path(__file__).resolve().parents[1] / "leaderboard" / "submissions"


@pytest.mark.slow
@pytest.mark.parametrize("name", ["reference-exp1_random", "reference-exp1_hgrail"])
def test_rerun_2_passes_on_a_reference_and_fails_edited(name: str, tmp_path: Path) -> None:
    """Guards that the committed reference results replicate on this checkout (2 seeds), and
    that an edit is caught (made in every seed: editing the records changes the draw)."""
    path = REFERENCE / f"{name}.json.gz"
    assert len(verify(path, rerun=2, ledger=tmp_path / "ledger.jsonl")["rerun"]["exp1"]) == 2
    data = json.loads(gzip.decompress(path.read_bytes()))
    for run in data["runs"]:
        run["train"]["success"][-1][0] = 1 - run["train"]["success"][-1][0]
    edited = tmp_path / "edited.json"
    edited.write_text(json.dumps(data))
    with pytest.raises(UserError, match="does not replicate: outcome"):
        verify(edited, rerun=2)
