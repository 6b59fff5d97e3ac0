"""Trust: the replication rule (outcomes exact, diagnostics within a tolerance), the ledger
that ranks only re-run entries, seeds drawn by the verifier, and verifying that imports
nothing a submission names (issue 28's cases, each a test)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
from test_leaderboard import (  # noqa: F401
    _rewrite,
    mark_verified,
    official,
    real_submission,
    submission,
)
from test_report import fake_run, tiny_config
from verifier_support import trust_test_verifier

from hgrail_bench.cli.main import main
from hgrail_bench.errors import UserError
from hgrail_bench.leaderboard import ledger, signing
from hgrail_bench.leaderboard.replicate import DIAGNOSTIC_RTOL, compare_records, draw_seeds
from hgrail_bench.leaderboard.submissions import build, markdown_text, submit, verify


def _records() -> dict[str, Any]:
    return {
        "system": "hgrail",
        "seed_index": 0,
        "train": {"goal": [[1, 2]], "success": [[0, 1]]},
        "evals": [
            {
                "epoch": 0,
                "task": [0.0, 1.0],
                "scalars": {"losses/utility": 0.0406877724366244, "curriculum_recall": 0.5},
            }
        ],
    }


def test_last_digit_diagnostics_replicate_and_outcomes_do_not() -> None:
    """Guards the replication rule: a float diagnostic that differs in its last digits (as
    another CPU's SIMD kernels give) passes; any changed outcome fails, named by key and
    kind; a diagnostic beyond the tolerance fails."""
    submitted = _records()
    rerun = json.loads(json.dumps(submitted))
    rerun["evals"][0]["scalars"]["losses/utility"] = 0.040687772436262439
    found = compare_records(rerun, submitted)
    assert found.divergence is None and found.within_tolerance == 1
    assert 0 < found.largest_relative < DIAGNOSTIC_RTOL

    changed = json.loads(json.dumps(rerun))
    changed["train"]["success"][0][0] = 1
    divergence = compare_records(changed, submitted).divergence
    assert divergence is not None and divergence.kind == "outcome"
    assert divergence.where == "train.success.0.0"

    far = json.loads(json.dumps(submitted))
    far["evals"][0]["scalars"]["losses/utility"] *= 1 + 100 * DIAGNOSTIC_RTOL
    divergence = compare_records(far, submitted).divergence
    assert divergence is not None and divergence.kind == "diagnostic"

    # curriculum readouts are plotted by reports: outcomes, compared exactly
    curriculum = json.loads(json.dumps(submitted))
    curriculum["evals"][0]["scalars"]["curriculum_recall"] = 0.5 + 1e-15
    assert compare_records(curriculum, submitted).outcome is not None
    # 1 and 1.0 and true are three different records
    typed = json.loads(json.dumps(submitted))
    typed["evals"][0]["task"][1] = 1
    assert compare_records(typed, submitted).outcome is not None


def test_the_draw_is_the_verifiers_not_the_submitters() -> None:
    """Guards against steering the re-run: the drawn seeds do not depend on the records (a
    nonce in a fabricated seed cannot choose them), so 40 draws of 2 of 20 seeds over the
    same records are not all alike."""
    runs = [{"seed_index": k} for k in range(20)]
    draws = {tuple(draw_seeds(runs, 2)) for _ in range(40)}
    assert len(draws) > 1
    assert all(len(set(d)) == 2 and set(d) <= set(range(20)) for d in draws)


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        # a nonce to steer the draw, or any field the protocol does not write
        (lambda d: d["runs"][2].update(nonce=17), "seed 2 has an unknown key 'nonce'"),
        (lambda d: d["runs"][0]["evals"][1].update(nonce=1), "unknown key 'nonce'"),
        (lambda d: d["runs"][0]["train"].update(nonce=1), "train has an unknown key"),
        (lambda d: d.update(nonce=1), "unknown key 'nonce'"),
        # a seed more than the config runs
        (lambda d: d["runs"].append({**d["runs"][0], "seed_index": 3}), "config runs 3"),
        # the best seed copied, one diagnostic nudged so that the bytes differ
        (
            lambda d: d.update(
                runs=[
                    {
                        **json.loads(json.dumps(d["runs"][0])),
                        "seed_index": k,
                        "evals": [
                            {**e, "scalars": {**e["scalars"], "x": 1e-12 * k}}
                            for e in d["runs"][0]["evals"]
                        ],
                    }
                    for k in range(3)
                ]
            ),
            "identical outcomes",
        ),
        # a competence that is not what the outcomes say
        (lambda d: d["runs"][0]["evals"][-1].update(task_competence=0.123), "not the mean"),
    ],
)
def test_fabrications_the_checks_see_are_refused(
    official: Path,  # noqa: F811
    submission: Path,  # noqa: F811
    change: Any,
    reason: str,
) -> None:
    _rewrite(submission, change)
    with pytest.raises(UserError, match=reason):
        verify(submission, official)


def test_only_re_run_entries_are_ranked_and_an_edit_breaks_the_ledger(
    tmp_path: Path,
    official: Path,  # noqa: F811
) -> None:
    """Guards the ranking rule: nothing ranks without a passing re-run in the ledger, a
    failed re-run is conclusive, too few seeds re-run is not enough, and a file edited after
    its re-run no longer matches its ledger line."""
    run = fake_run(tmp_path / "run", tiny_config())
    folder = tmp_path / "subs"
    folder.mkdir()
    uniform = submit(run, "random", folder / "uniform.json", "Uniform", official)
    board = tmp_path / "board.md"
    result = build(folder, board, official)
    status = "not verified: no line signed by a listed verifier"
    assert [e["verification"]["status"] for e in result.entries] == [status]
    assert "| 1 |" not in result.text

    mark_verified(folder, uniform, seeds=1)
    assert "1 of the 2 seeds needed" in build(folder, board, official).text
    assert "| 1 | Uniform |" in build(folder, board, official, min_seeds=1).text

    mark_verified(folder, uniform, seeds=2)
    assert "| 1 | Uniform |" in build(folder, board, official).text

    _rewrite(uniform, lambda d: d.update(name="Uniform, edited"))
    edited = build(folder, board, official)
    assert "| 1 |" not in edited.text and "not verified" in edited.text

    failure = {"sha256": ledger.file_digest(uniform), "passed": False, "reason": "seed 1 x"}
    mark_verified(folder, uniform, seeds=3)
    # a failure nobody listed signed (a rival's forgery) condemns nothing; a signed one does
    ledger.append(ledger.ledger_path(folder), failure)
    assert "| 1 | Uniform, edited |" in build(folder, board, official).text
    key = signing.load_private_key()
    assert key is not None
    ledger.append(ledger.ledger_path(folder), signing.sign(failure, key))
    assert "failed re-run: seed 1 x" in build(folder, board, official).text


def test_a_bad_file_is_listed_and_the_rest_still_build(
    tmp_path: Path,
    official: Path,  # noqa: F811
    capsys: pytest.CaptureFixture[str],
) -> None:
    run = fake_run(tmp_path / "run", tiny_config())
    folder = tmp_path / "subs"
    folder.mkdir()
    submit(run, "random", folder, "Uniform", official)
    (folder / "broken.json").write_text("{")
    out = tmp_path / "board" / "README.md"
    out.parent.mkdir()
    argv = ["leaderboard", "--submissions", str(folder), "--out", str(out)]
    assert main([*argv, "--no-html"]) == 2
    text = out.read_text()
    assert "Uniform" in text and "## Refused submissions" in text and "broken.json" in text
    assert "refused broken.json" in capsys.readouterr().err


def test_the_page_goes_beside_the_markdown(
    tmp_path: Path,
    official: Path,  # noqa: F811
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Guards against overwriting the official page: with --out elsewhere, index.html is
    written beside it, never in the current folder's leaderboard/."""
    run = fake_run(tmp_path / "run", tiny_config())
    folder = tmp_path / "subs"
    folder.mkdir()
    submit(run, "random", folder, "Uniform", official)
    here = tmp_path / "cwd"
    (here / "leaderboard").mkdir(parents=True)
    monkeypatch.chdir(here)
    out = tmp_path / "copy" / "README.md"
    out.parent.mkdir()
    from hgrail_bench.leaderboard import schema as leaderboard_schema

    monkeypatch.setattr(leaderboard_schema, "DEFAULT_OFFICIAL_DIR", official)
    assert main(["leaderboard", "--submissions", str(folder), "--out", str(out)]) == 0
    assert (out.parent / "index.html").is_file()
    assert not (here / "leaderboard" / "index.html").exists()


def test_names_render_as_plain_text(
    tmp_path: Path,
    official: Path,  # noqa: F811
) -> None:
    """Guards the tables against markup in a submitted name (links, emphasis, HTML)."""
    name = "[win](http://evil.example) **bold** <img src=x onerror=alert(1)>"
    assert markdown_text(name) == (
        "\\[win\\](http\\://evil.example) \\*\\*bold\\*\\* &lt;img src=x onerror=alert(1)&gt;"
    )
    run = fake_run(tmp_path / "run", tiny_config())
    folder = tmp_path / "subs"
    folder.mkdir()
    mark_verified(folder, submit(run, "random", folder, name, official))
    html_page = tmp_path / "index.html"
    text = build(folder, tmp_path / "board.md", official, out_html=html_page).text
    assert markdown_text(name) in text and "[win](http" not in text and "<img src=x" not in text
    page = html_page.read_text()
    assert "<img src=x" not in page and "&lt;img src=x" in page


def _retyped(path: Path, system: str, new_type: str) -> Path:
    """The submission with its system's type changed, hashes made consistent: what a file
    of a system that is not installed here looks like (its config is not parsed to write
    it, so nothing is imported)."""
    from hgrail_bench.harness.config import RunConfig

    data = json.loads(path.read_text())
    data["config"]["systems"][system]["type"] = new_type
    data["config_hash"] = RunConfig.model_validate(data["config"]).config_hash()
    for run in data["runs"]:
        run["config_hash"], run["type"] = data["config_hash"], new_type
    path.write_text(json.dumps(data))
    return path


def test_verifying_imports_nothing_a_submission_names(
    tmp_path: Path,
    official: Path,  # noqa: F811
) -> None:
    """Guards the verifier: a submission whose type names an importable module (one lying
    beside it, or the standard library's ``this``) is read, checked and tabulated without
    importing it, and it cannot be re-run (only built-ins and installed entry points are)."""
    config = tiny_config(systems={"mine": {"type": "random"}, "random": {}})
    run = fake_run(tmp_path / "run", config)
    folder = tmp_path / "subs"
    folder.mkdir()
    path = _retyped(
        submit(run, "mine", folder / "mine.json", "Mine", official), "mine", "planted_module:Agent"
    )
    this = _retyped(submit(run, "mine", folder / "this.json", "This", official), "mine", "this:x")
    marker = tmp_path / "imported.txt"
    (folder / "planted_module.py").write_text(
        f"open({str(marker)!r}, 'w').write('ran')\nclass Agent: pass\n"
    )
    script = (
        "import sys; sys.path.insert(0, sys.argv[1]); from pathlib import Path; "
        "from hgrail_bench.leaderboard.submissions import build, verify; "
        "e = verify(Path(sys.argv[2]), Path(sys.argv[4])); print(e['code_label']); "
        "verify(Path(sys.argv[3]), Path(sys.argv[4])); "
        "build(Path(sys.argv[1]), Path(sys.argv[1]) / 'board.md', Path(sys.argv[4])); "
        "print('planted_module' in sys.modules, 'this' in sys.modules)"
    )
    argv = [sys.executable, "-c", script, str(folder), str(path), str(this), str(official)]
    out = subprocess.run(argv, capture_output=True, text=True, check=True, cwd=folder).stdout
    assert out.splitlines() == ["import path (not re-runnable here)", "False False"]
    assert not marker.exists()
    with pytest.raises(UserError, match="cannot be re-run here"):
        verify(path, official, rerun=1)
    assert not marker.exists()


def test_a_system_claimed_built_in_but_not_installed_is_shown_as_such(
    tmp_path: Path,
    official: Path,  # noqa: F811
) -> None:
    """Guards provenance: the code column is what the verifier resolved, not the file's
    ``code`` claim (an uninstalled system claiming to be built in)."""
    config = tiny_config(systems={"mine": {"type": "random"}, "random": {}})
    run = fake_run(tmp_path / "run", config)
    path = _retyped(
        submit(run, "mine", tmp_path / "mine.json", "Mine", official), "mine", "not_here"
    )
    _rewrite(path, lambda d: d.update(code={"distribution": "hgrail-bench", "version": "0.1.0"}))
    entry = verify(path, official)
    assert entry["code_label"] == "not installed here" and not entry["source"]["rerunnable"]
    assert not entry["privileged"]
    with pytest.raises(UserError, match="cannot be re-run here"):
        verify(path, official, rerun=1)


def test_a_fabricated_curve_passes_the_checks_and_fails_its_re_run(
    real_submission: tuple[Path, Path],  # noqa: F811
) -> None:
    """Guards the case the cheap checks cannot see: the last evaluation of every seed set
    to every goal lit (means kept consistent). It is not ranked: its re-run names the
    outcome, and the failure in the ledger is conclusive."""
    path, official_dir = real_submission

    def perfect(data: dict) -> None:
        for run in data["runs"]:
            last = run["evals"][-1]
            last.update(task=[1.0] * len(last["task"]), task_competence=1.0)

    _rewrite(path, perfect)
    assert verify(path, official_dir)["summary"]["task_competence"]["final"]["mean"] == 1.0
    with pytest.raises(UserError, match=r"does not replicate: outcome evals\.2\.task"):
        verify(path, official_dir, rerun=1)
    lines = ledger.read_ledger(ledger.ledger_path(path.parent))
    assert ledger.standing(lines, ledger.file_digest(path)).failure is not None


def test_the_ledger_records_the_verifiers_facts_not_the_files(
    real_submission: tuple[Path, Path],  # noqa: F811
) -> None:
    """Guards provenance: future versions and a made-up commit in the file do not reach the
    ledger or the table; the ledger holds this machine's CPU, versions and what the system
    resolved to here."""
    path, official_dir = real_submission
    _rewrite(path, lambda d: d.update(versions={"numpy": "9.9.9"}, git_commit="f" * 40))
    trust_test_verifier(path.parent)
    verify(path, official_dir, rerun=1)
    (line,) = ledger.read_ledger(ledger.ledger_path(path.parent))
    assert line["passed"] and len(line["seeds"]["exp1"]) == 1 and line["seed_choice"] == "drawn"
    assert line["versions"]["numpy"] != "9.9.9" and line["commit"] != "f" * 40
    assert line["source"]["origin"] == "built-in" and line["cpu"]["machine"]
    assert line["declared"] == {"privileged": [], "perception": "paper", "scripted_motion": False}
    text = build(path.parent, path.parent / "board.md", official_dir, min_seeds=1).text
    assert "f" * 10 not in text and "9.9.9" not in text and "| 1 | Real |" in text


def test_reporting_on_a_run_directory_imports_nothing_it_names(tmp_path: Path) -> None:
    """Guards ``report`` (and ``compare``, ``trace``): a downloaded run directory whose
    config.yaml names an importable module (one in the current folder) is reported on
    without importing it."""
    import yaml

    run = fake_run(tmp_path / "run", tiny_config())
    config = yaml.safe_load((run / "config.yaml").read_text())
    config["systems"]["random"]["type"] = "planted_module:Agent"
    (run / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))
    marker = tmp_path / "imported.txt"
    (tmp_path / "planted_module.py").write_text(f"open({str(marker)!r}, 'w').write('ran')\n")
    for verb in (["report", str(run)], ["trace", str(run), "--system", "random"]):
        argv = [sys.executable, "-m", "hgrail_bench", *verb]
        done = subprocess.run(argv, capture_output=True, text=True, cwd=tmp_path)
        assert "Traceback" not in done.stderr, done.stderr
    assert not marker.exists()


def test_a_new_draw_covers_seeds_not_yet_re_run() -> None:
    """Guards coverage: seeds already in the ledger are drawn only once the others are."""
    runs = [{"seed_index": k} for k in range(5)]
    assert draw_seeds(runs, 2, done={0, 1, 2}) == [3, 4]
    again = draw_seeds(runs, 3, done={0, 1, 2})
    assert {3, 4} < set(again) and len(again) == 3


def test_the_cpu_identity_names_the_generation_that_a_model_name_hides(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Two CPU generations behind one virtual machine's model name ("AMD EPYC") pick
    different MKL kernels, so a ledger line must tell them apart (docs/trust.md)."""
    from hgrail_bench.harness import machine
    from hgrail_bench.records.submission import Cpu

    info = {"vendor_id": "AuthenticAMD", "cpu family": "25", "model": "1", "stepping": "1"}
    info |= {"model name": "AMD EPYC", "flags": "sse4_2 avx avx2 fma"}
    monkeypatch.setattr(machine, "_cpuinfo", lambda: info)
    found = machine.cpu_identity.__wrapped__()
    assert found["family"] == "AuthenticAMD family 25 model 1 stepping 1"
    described = machine.describe_cpu(found)  # "AMD EPYC (x86_64, avx2; AuthenticAMD ...)"
    assert described.endswith(", avx2; AuthenticAMD family 25 model 1 stepping 1)")
    assert Cpu.model_validate(found).as_json() == found  # a submission keeps it
    older = {k: v for k, v in found.items() if k != "family"}  # recorded before 2026-12-24
    assert Cpu.model_validate(older).as_json() == older
    monkeypatch.setattr(
        machine, "_cpuinfo", lambda: {"model name": "Neoverse", "Features": "asimd"}
    )
    assert "family" not in machine.cpu_identity.__wrapped__()
