"""The command line end to end, with tiny budgets."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import pytest
import yaml

from hgrail_bench.cli.main import build_parser, main


def test_run_then_report(
    tmp_path: Path, tiny_data: dict[str, Any], capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(tiny_data))
    out = tmp_path / "run"
    argv = ["run", str(config), "--out", str(out), "--workers", "1", "--quiet"]
    assert main([*argv, "--systems", "oracle", "--seeds", "1", "--epochs", "4"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["systems"]) == ["oracle"]
    assert summary["systems"]["oracle"]["task_competence"]["final"]["mean"] == 1.0
    assert main(["report", str(out)]) == 0
    assert "oracle" in capsys.readouterr().out
    assert list((out / "plots").glob("*.png"))


def test_report_of_a_missing_directory_exits_2(tmp_path: Path) -> None:
    assert main(["report", str(tmp_path / "nothing")]) == 2


def test_a_file_is_not_a_run_directory(
    tmp_path: Path, tiny_data: dict[str, Any], capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(tiny_data))
    existing = tmp_path / "notes.txt"
    existing.write_text("not a run")
    assert main(["run", str(config), "--out", str(existing), "--quiet"]) == 2
    assert main(["report", str(existing)]) == 2
    assert main(["compare", str(existing)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 3 and all("notes.txt is a file" in line for line in lines)
    assert existing.read_text() == "not a run"


def test_systems_missing_from_a_config_are_pointed_to_the_config_that_has_them(
    tmp_path: Path, tiny_data: dict[str, Any], capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "base.yaml").write_text(yaml.safe_dump(tiny_data))
    same_world = {**tiny_data, "systems": {"hgrail": {}}}
    (tmp_path / "with_hgrail.yaml").write_text(yaml.safe_dump(same_world))
    other_world = {**same_world, "protocol": {**tiny_data["protocol"], "epochs": 3}}
    (tmp_path / "longer.yaml").write_text(yaml.safe_dump(other_world))
    argv = ["run", str(tmp_path / "base.yaml"), "--out", str(tmp_path / "run"), "--quiet"]
    assert main([*argv, "--systems", "hgrail"]) == 2
    error = capsys.readouterr().err.strip()
    assert error.endswith(f"; {tmp_path / 'with_hgrail.yaml'} has them"), error
    assert main([*argv, "--systems", "nosuch"]) == 2
    assert "--set 'systems.nosuch={}'" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()


def test_bench_prints_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "--batch", "64", "--gym-steps", "500", "--json"]) == 0
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    progress = [line.split(",")[0] for line in captured.err.splitlines()]
    assert progress == [f"bench: {k}/3 timings done" for k in (1, 2, 3)]
    assert result["gym_env_steps_per_s"] > 0 and result["batched_steps_per_s"] > 0


def test_render_writes_a_gif(tmp_path: Path, tiny_data: dict[str, Any]) -> None:
    pytest.importorskip("hgrail_bench.harness.video")
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(tiny_data))
    out = tmp_path / "epoch.gif"
    assert main(["render", str(config), "--system", "oracle", "--out", str(out)]) == 0
    assert out.stat().st_size > 0
    assert main(["render", str(config), "--system", "nosuch", "--out", str(out)]) == 2
    assert main(["render", str(config), "--system", "oracle", "--out", "epoch.avi"]) == 2


@pytest.mark.robosuite
def test_run_on_the_robot_writes_the_usual_run_directory(
    tmp_path: Path, tiny_data: dict[str, Any]
) -> None:
    pytest.importorskip("robosuite")
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(tiny_data))
    out = tmp_path / "robot"
    argv = ["run", str(config), "--out", str(out), "--backend", "robosuite", "--quiet"]
    assert main([*argv, "--systems", "oracle", "--seeds", "1", "--epochs", "1"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["systems"]["oracle"]["task_competence"]["final"]["mean"] == 1.0
    assert summary["systems"]["oracle"]["skill_competence"]["final"]["mean"] == 1.0
    assert (out / "raw" / "oracle" / "seed_000.json").exists()


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    (sub,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return dict(sub.choices)


def test_every_argument_has_help_text() -> None:
    missing = [
        f"{name} {action.dest}"
        for name, parser in _subcommands().items()
        for action in parser._actions
        if not isinstance(action, argparse._HelpAction) and not action.help
    ]
    assert missing == []


def test_render_lists_only_the_flags_it_uses() -> None:
    text = _subcommands()["render"].format_help()
    for irrelevant in ("--seeds", "--epochs", "--systems"):
        assert irrelevant not in text
    assert "--set" in text and "--backend" in text


def test_compare_help_states_its_rule() -> None:
    text = " ".join(_subcommands()["compare"].format_help().split())
    assert "Only runs of one protocol compare" in text


def test_an_out_folder_that_cannot_be_written_is_one_line_before_any_run(
    tmp_path: Path, tiny_data: dict[str, Any], capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(tiny_data))
    assert main(["run", str(config), "--out", "/proc/nope", "--quiet"]) == 2
    assert main(["run", "--suite", "random-test", "--out", "/proc/nope", "--quiet"]) == 2
    error = "hgrail-bench run: error: --out /proc/nope: cannot write there"
    assert capsys.readouterr().err.splitlines() == [f"{error} (No such file or directory)"] * 2


def test_a_gl_library_named_by_mujoco_gl_but_missing_is_one_line_before_a_robot_run(
    tmp_path: Path,
    tiny_data: dict[str, Any],
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from hgrail_bench.envs import gl_check

    monkeypatch.setattr(gl_check, "library_loads", lambda name, sonames: False)
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(tiny_data))
    out = tmp_path / "robot"
    assert main(["run", str(config), "--out", str(out), "--backend", "robosuite", "--quiet"]) == 2
    (error,) = capsys.readouterr().err.splitlines()
    assert "MUJOCO_GL=osmesa but libOSMesa is not installed" in error
    assert "apt-get install libosmesa6" in error and "unset MUJOCO_GL" in error
    assert not out.exists()
    assert main(["bench", "--backend", "robosuite", "--steps", "1"]) == 2
    assert "libosmesa6" in capsys.readouterr().err
    # a kinematic run loads no GL: nothing to check
    assert (
        main(
            [
                "run",
                str(config),
                "--out",
                str(out),
                "--epochs",
                "1",
                "--seeds",
                "1",
                "--systems",
                "oracle",
                "--quiet",
                "--workers",
                "1",
            ]
        )
        == 0
    )


@pytest.mark.parametrize(
    ("value", "loads", "refused"),
    [
        ("osmesa", False, True),
        ("osmesa", True, False),
        ("egl", False, True),
        ("glfw", False, False),
        ("disable", False, False),
        (None, False, False),
    ],
)
def test_check_user_gl(value: str | None, loads: bool, refused: bool) -> None:
    from hgrail_bench.envs.gl_check import check_user_gl
    from hgrail_bench.errors import UserError

    environ = {} if value is None else {"MUJOCO_GL": value}
    if refused:
        with pytest.raises(UserError, match=f"MUJOCO_GL={value} but lib"):
            check_user_gl(environ, lambda name, sonames: loads)
    else:
        check_user_gl(environ, lambda name, sonames: loads)


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    from hgrail_bench import __version__

    with pytest.raises(SystemExit) as exit_:
        main(["--version"])
    assert exit_.value.code == 0
    assert capsys.readouterr().out == f"hgrail-bench {__version__}\n"


def test_compare_refuses_a_reference_of_another_protocol_in_one_line(
    tmp_path: Path, tiny_data: dict[str, Any], capsys: pytest.CaptureFixture[str]
) -> None:
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(tiny_data))
    out = tmp_path / "run"
    argv = ["run", str(config), "--out", str(out), "--systems", "oracle", "--seeds", "1"]
    assert main([*argv, "--epochs", "2", "--workers", "1", "--quiet"]) == 0
    capsys.readouterr()
    reference = Path(__file__).parents[1] / "leaderboard/submissions/reference-exp1_random.json.gz"
    assert main(["compare", str(out), str(reference)]) == 2
    assert main(["compare", str(out), "--references", "exp9"]) == 2
    assert main(["compare", str(reference)]) == 2
    assert capsys.readouterr().err.splitlines() == [
        f"hgrail-bench compare: error: {reference}: its protocol differs from {out}'s at "
        "protocol.checkpoint_every; only runs of one protocol compare",
        "hgrail-bench compare: error: --references: 'exp9' is not an official protocol "
        "(known: exp1, exp2, exp1_robot)",
        "hgrail-bench compare: error: compare needs at least one run directory (it sets the "
        "protocol)",
    ]
