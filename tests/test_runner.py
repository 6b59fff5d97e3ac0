"""The run harness: run directories, worker-count independence, resume after SIGKILL."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from hgrail_bench.errors import UserError
from hgrail_bench.harness import jobs, runner, scheduling
from hgrail_bench.harness.config import RunConfig, parse_config
from hgrail_bench.harness.progress import RunProgress
from hgrail_bench.harness.protocol import UnitStopped
from hgrail_bench.harness.run_dir import RunDir, Unit
from hgrail_bench.harness.runner import run
from hgrail_bench.harness.storage import read_json


def _strip_volatile(summary: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in summary.items() if k != "versions"}


def test_run_directory_contents(tiny_config: RunConfig, tmp_path: Path) -> None:
    out = tmp_path / "run"
    summary = run(tiny_config, out, workers=1, show_progress=False)
    assert summary["config_hash"] == tiny_config.config_hash()
    for name in ("config.yaml", "manifest.json", "summary.json"):
        assert (out / name).exists()
    for system in ("random", "oracle"):
        for k in range(2):
            records = read_json(out / "raw" / system / f"seed_{k:03d}.json")
            assert records["epochs_done"] == 6
            assert list((out / "tb" / system / f"seed_{k:03d}").glob("events.out.tfevents.*"))
    assert not list((out / "ckpt").rglob("*.npz")) if (out / "ckpt").exists() else True
    oracle = summary["systems"]["oracle"]["task_competence"]["final"]
    assert oracle["mean"] == 1.0
    assert summary["systems"]["random"]["task_competence"]["final"]["mean"] < 0.5


def test_same_summary_whatever_the_worker_count(tiny_config: RunConfig, tmp_path: Path) -> None:
    one = run(tiny_config, tmp_path / "one", workers=1, show_progress=False)
    two = run(tiny_config, tmp_path / "two", workers=2, show_progress=False)
    assert _strip_volatile(one) == _strip_volatile(two)
    for system in ("random", "oracle"):
        for k in range(2):
            name = Path("raw") / system / f"seed_{k:03d}.json"
            assert read_json(tmp_path / "one" / name) == read_json(tmp_path / "two" / name)


#: SB3 settings small enough that every model updates within a tiny run
TINY_SAC = {"learning_starts": 30, "buffer_size": 500, "batch_size": 16, "train_freq": 4}
SB3_LEARNERS: dict[str, dict[str, Any]] = {
    "hgrail_sac": {"skills": {**TINY_SAC, "net_arch": [16], "wait_for_reward": False}},
    "hier_sb3": {
        "skills": {**TINY_SAC, "net_arch": [16], "wait_for_reward": False},
        "high_level": {"learning_starts": 4, "batch_size": 4},
    },
    "flat_sac": {**TINY_SAC, "net_arch": [16], "her": True},
}


def _learners(
    tmp_path: Path, systems: dict[str, dict[str, Any]] | None = None, **protocol: int
) -> tuple[RunConfig, Path]:
    """Every learning system at a tiny budget, as a config file for the command line."""
    data = {
        "name": "learners",  # as the command line names it, so that the hashes agree
        "seeds": 2,
        "protocol": {"trials_per_epoch": 4, "trial_steps": 15, **protocol},
        "metrics": {"bootstrap": 200},
        "systems": systems or {"hgrail": {}, "mgrail": {}, "mgrail_chain": {}, "bandit_mdb": {}},
    }
    path = tmp_path / "learners.yaml"
    path.write_text(yaml.safe_dump(data))
    return parse_config(data), path


def _raw_bytes(root: Path, config: RunConfig) -> dict[Unit, bytes]:
    run_dir = RunDir(root)
    units = [Unit(s, k) for s in config.systems for k in range(config.seeds)]
    return {u: run_dir.raw(u).read_bytes() for u in units if run_dir.raw(u).exists()}


def test_every_learner_gives_the_same_records_whatever_the_worker_count(tmp_path: Path) -> None:
    """Guards that a seed's numbers depend on (system, seed) alone, not on which process ran
    it or what ran there before: state shared across units in one process (a module-level
    generator, a global seed) makes one worker's sequential records differ from two
    workers'. Every learning system, raw records compared byte for byte."""
    config, _ = _learners(tmp_path, epochs=4, eval_every=2)
    run(config, tmp_path / "one", workers=1, show_progress=False)
    run(config, tmp_path / "two", workers=2, show_progress=False)
    one, two = _raw_bytes(tmp_path / "one", config), _raw_bytes(tmp_path / "two", config)
    assert len(one) == 8 and one == two


def test_sb3_learners_give_the_same_records_whatever_the_worker_count(tmp_path: Path) -> None:
    """As above for the SB3 systems (SB3-skill H-GRAIL, the all-SB3 hierarchy, flat SAC):
    their models, buffers and global-generator copies are per unit."""
    config, _ = _learners(tmp_path, SB3_LEARNERS, epochs=4, eval_every=2)
    run(config, tmp_path / "one", workers=1, show_progress=False)
    run(config, tmp_path / "two", workers=2, show_progress=False)
    one, two = _raw_bytes(tmp_path / "one", config), _raw_bytes(tmp_path / "two", config)
    assert len(one) == 6 and one == two


def test_a_directory_with_another_config_is_refused(
    tiny_data: dict[str, Any], tmp_path: Path
) -> None:
    run(parse_config(tiny_data), tmp_path / "run", workers=1, show_progress=False)
    tiny_data["protocol"]["epochs"] = 4
    with pytest.raises(UserError, match="different config"):
        run(parse_config(tiny_data), tmp_path / "run", workers=1, show_progress=False)


def test_a_run_directory_resumes_with_a_subset_of_its_systems_to_the_same_bytes(
    tiny_data: dict[str, Any], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from hgrail_bench.cli.main import main

    tiny_data["systems"] = {"random": {}, "oracle": {}, "hgrail": {}}
    full = parse_config(tiny_data)
    whole = run(full, tmp_path / "whole", workers=1, show_progress=False)
    part = tmp_path / "part"
    RunDir(part).prepare(full)  # as a run of the whole config interrupted before any seed
    config = tmp_path / "three.yaml"
    config.write_text(yaml.safe_dump(tiny_data))
    argv = ["run", str(config), "--out", str(part), "--workers", "1", "--quiet"]
    assert main([*argv, "--systems", "oracle,random"]) == 0
    assert "not in the tables: hgrail 0/2 seeds finished" in capsys.readouterr().out
    summary = read_json(part / "summary.json")
    assert sorted(summary["systems"]) == ["oracle", "random"]
    assert summary["config_hash"] == full.config_hash()  # the directory's config
    assert not (part / "raw" / "hgrail").exists()
    assert main([*argv, "--systems", "hgrail"]) == 0
    for raw in sorted((tmp_path / "whole" / "raw").glob("*/*.json")):
        assert raw.read_bytes() == (part / raw.relative_to(tmp_path / "whole")).read_bytes()
    assert _strip_volatile(read_json(part / "summary.json")) == _strip_volatile(whole)
    # another setting of a system is not a subset: refused as another config
    tiny_data["systems"]["oracle"] = {"type": "random"}
    config.write_text(yaml.safe_dump(tiny_data))
    assert main([*argv, "--systems", "oracle"]) == 2
    assert "holds a different config" in capsys.readouterr().err


def test_a_run_of_another_backend_calibration_is_not_resumed(
    tiny_config: RunConfig, tmp_path: Path
) -> None:
    root = tmp_path / "run"
    RunDir(root).prepare(tiny_config)
    manifest = read_json(root / "manifest.json")
    assert manifest["calibration"] == "point-wrist-1"
    (root / "manifest.json").write_text(json.dumps({**manifest, "calibration": "older"}))
    with pytest.raises(UserError, match="calibration 'older'"):
        RunDir(root).prepare(tiny_config)
    robot = RunDir(tmp_path / "robot")
    robot.prepare(tiny_config.model_copy(update={"backend": "robosuite"}))
    # A robot run that stores no calibration was made with the fingers, before the stylus.
    del manifest["calibration"]
    (robot.root / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(UserError, match="fingers"):
        robot.prepare(tiny_config.model_copy(update={"backend": "robosuite"}))


def test_rerun_of_a_finished_run_recomputes_nothing(tiny_config: RunConfig, tmp_path: Path) -> None:
    out = tmp_path / "run"
    run(tiny_config, out, workers=1, show_progress=False)
    raw = out / "raw" / "oracle" / "seed_000.json"
    stamp = raw.stat().st_mtime_ns
    run(tiny_config, out, workers=1, show_progress=False)
    assert raw.stat().st_mtime_ns == stamp


@pytest.mark.parametrize(
    "system",
    [
        "hgrail",
        pytest.param("hgrail_sac", marks=pytest.mark.slow),  # 30 s each on the loaded machine
        pytest.param("hier_sb3", marks=pytest.mark.slow),
    ],
)
def test_a_learner_killed_mid_seed_resumes_to_the_same_bytes(system: str, tmp_path: Path) -> None:
    """Guards exact resumption: a learner is SIGKILLed half-way through its second seed (the
    first one stored), rerun by the same command, and its raw records must equal an
    uninterrupted run's byte for byte. Anything a checkpoint fails to restore (the
    evaluation's random stream, an agent generator, an SB3 model, a replay buffer, the
    records of the epochs since the checkpoint) changes them; a finished seed must not be
    rewritten."""
    params = SB3_LEARNERS.get(system, {})
    config, config_path = _learners(
        tmp_path, {system: params}, epochs=30, eval_every=5, checkpoint_every=3
    )
    out = tmp_path / "killed"
    command = [sys.executable, "-m", "hgrail_bench", "run", str(config_path)]
    command += ["--out", str(out), "--workers", "1", "--quiet"]
    proc = subprocess.Popen(
        command, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    run_dir = RunDir(out)
    first, second = Unit(system, 0), Unit(system, 1)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if run_dir.raw(first).exists() and run_dir.checkpoint(second).exists():
            break  # seed 0 stored, seed 1 past its first checkpoint and unfinished
        time.sleep(0.01)
    assert proc.poll() is None, "the run finished before it could be interrupted"
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not run_dir.raw(second).exists(), "killed too late: seed 1 had finished"
    kept = run_dir.raw(first).read_bytes()
    resumed = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr
    assert run_dir.raw(first).read_bytes() == kept  # the finished seed is kept as it was
    reference = run(config, tmp_path / "whole", workers=1, show_progress=False)
    assert _raw_bytes(out, config) == _raw_bytes(tmp_path / "whole", config)
    assert _strip_volatile(read_json(out / "summary.json")) == _strip_volatile(reference)


def _interrupt_at(
    monkeypatch: pytest.MonkeyPatch,
    at: Unit,
    epoch: int,
    times: int = 1,
    signum: int = signal.SIGINT,
) -> None:
    """Send Ctrl-C (SIGINT, or ``signum``) to this process ``times`` times when ``at`` reports
    ``epoch`` (a sequential run reports each epoch in the main process: deterministic)."""
    put = scheduling._LocalProgress.put

    def put_then_interrupt(self: Any, item: tuple[Unit, int]) -> None:
        put(self, item)
        if item == (at, epoch):
            for _ in range(times):
                os.kill(os.getpid(), signum)

    monkeypatch.setattr(scheduling._LocalProgress, "put", put_then_interrupt)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "kill"])
def test_first_interrupt_finishes_the_epoch_then_a_rerun_resumes(
    tiny_data: dict[str, Any],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    signum: int,
) -> None:
    tiny_data["protocol"]["checkpoint_every"] = 50  # the stop itself must checkpoint
    config = parse_config(tiny_data)
    out = tmp_path / "run"
    _interrupt_at(monkeypatch, Unit("random", 1), 2, signum=signum)
    with pytest.raises(runner.RunInterrupted, match=r"3 of 4 runs unfinished"):
        run(config, out, workers=1, show_progress=False)
    assert scheduling.STOPPING in capsys.readouterr().err
    run_dir = RunDir(out)
    assert run_dir.finished(Unit("random", 0), config)
    assert runner._resumed_epochs(run_dir, Unit("random", 1)) == 2
    assert not (out / "raw" / "oracle").exists()  # no new unit was started

    monkeypatch.undo()
    summary = run(config, out, workers=1, show_progress=False)
    err = capsys.readouterr().err
    assert (
        f"resuming {out}: 1 of 4 runs finished (kept), 1 continued from epoch 2, 2 from the start"
    ) in err
    reference = run(config, tmp_path / "whole", workers=1, show_progress=False)
    assert _strip_volatile(summary) == _strip_volatile(reference)
    # The resumed seed's timing sums both sessions: its steps are all the records' steps.
    timing = json.loads((out / "timing" / "random" / "seed_001.json").read_text())
    raw = json.loads((out / "raw" / "random" / "seed_001.json").read_text())
    assert timing["sessions"] == 2 and timing["resumed_from_epoch"] == 2
    assert timing["train_steps"] == sum(map(sum, raw["train"]["steps"]))
    whole = json.loads((tmp_path / "whole" / "timing" / "random" / "seed_001.json").read_text())
    assert timing["eval_steps"] == whole["eval_steps"] and whole["sessions"] == 1


def test_an_interrupt_during_the_last_epoch_is_not_an_interruption(
    tiny_config: RunConfig, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    last = Unit("oracle", tiny_config.seeds - 1)
    _interrupt_at(monkeypatch, last, tiny_config.protocol.epochs)
    summary = run(tiny_config, tmp_path / "run", workers=1, show_progress=False)
    assert set(summary["systems"]) == {"random", "oracle"}


def test_second_interrupt_stops_at_once(
    tiny_config: RunConfig, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    _interrupt_at(monkeypatch, Unit("random", 0), 2, times=2)
    with pytest.raises(KeyboardInterrupt) as stopped:
        run(tiny_config, tmp_path / "run", workers=1, show_progress=False)
    assert not isinstance(stopped.value, runner.RunInterrupted)  # raised before the epoch's end
    assert not (tmp_path / "run" / "raw").exists()


def test_interrupt_stops_worker_processes_at_an_epoch_end(
    tiny_data: dict[str, Any], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    tiny_data["systems"] = {"random": {}}
    tiny_data["protocol"].update(epochs=400, eval_every=100, checkpoint_every=1000)
    config = parse_config(tiny_data)
    advance = RunProgress.advance
    sent: list[int] = []

    def advance_then_interrupt(self: RunProgress, epochs: int) -> None:
        advance(self, epochs)
        if not sent:  # at the first report from a worker
            sent.append(epochs)
            os.kill(os.getpid(), signal.SIGINT)

    monkeypatch.setattr(RunProgress, "advance", advance_then_interrupt)
    with pytest.raises(runner.RunInterrupted):
        run(config, tmp_path / "run", workers=2, show_progress=False)
    # The worker that reported got the stop and checkpointed at the end of an epoch (the
    # checkpoint interval alone would not have); a unit not started yet stays unstarted.
    run_dir = RunDir(tmp_path / "run")
    stopped_at = [runner._resumed_epochs(run_dir, Unit("random", k)) for k in range(2)]
    assert any(0 < epochs < 400 for epochs in stopped_at), stopped_at
    assert not (tmp_path / "run" / "raw").exists()


def test_a_worker_whose_driver_died_checkpoints_and_stops(
    tiny_data: dict[str, Any], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    tiny_data["protocol"]["checkpoint_every"] = 50
    config = parse_config(tiny_data)
    out = tmp_path / "run"
    run_dir = RunDir(out)
    run_dir.prepare(config)
    monkeypatch.setattr(jobs, "_DRIVER_PID", os.getppid() + 1)  # not our parent: orphaned
    with pytest.raises(UnitStopped) as stopped:
        jobs.run_unit(config.resolved(), Unit("random", 0), str(out))
    assert stopped.value.args == (1,)  # after its first epoch, not at the end of the seed
    assert runner._resumed_epochs(run_dir, Unit("random", 0)) == 1

    def exit_raises(code: int) -> None:
        raise SystemExit(code)

    monkeypatch.setattr(os, "_exit", exit_raises)  # the pool's worker exits, once stopped
    with pytest.raises(SystemExit):
        scheduling._run_job_in_worker(config.resolved(), (Unit("random", 1),), str(out))
    assert runner._resumed_epochs(run_dir, Unit("random", 1)) == 1


def test_progress_names_the_run_directory_its_unit_and_the_time_left() -> None:
    import io

    from rich.console import Console

    progress = RunProgress("runs/mine", 4, 1, 10, 15, show=True)
    console = Console(file=io.StringIO(), width=200)
    console.print(progress.bar.make_tasks_table(progress.bar.tasks))
    line = console.file.getvalue()
    assert "runs/mine" in line
    assert "15/40 epochs of all runs" in line and "1/4 runs done" in line
    assert "ETA" in line


def test_progress_writes_plain_lines_to_a_log(capsys: pytest.CaptureFixture) -> None:
    progress = RunProgress("runs/mine", 4, 1, 10, 10, show=True, log_every_s=0.0)
    assert progress.log_lines  # pytest's captured stderr is not a terminal, as a log file
    progress.advance(5)
    progress.unit_finished()
    lines = capsys.readouterr().err.splitlines()
    assert lines[0].startswith("runs/mine: 15/40 epochs of all runs, 1/4 runs done, 0:00:")
    assert "2/4 runs done" in lines[1] and "ETA 0:" in lines[1]
    quiet = RunProgress("runs/mine", 4, 1, 10, 10, show=False, log_every_s=0.0)
    quiet.advance(5)
    assert capsys.readouterr().err == ""


def test_a_huge_budget_is_warned_about_with_its_estimated_cost(
    tiny_config: RunConfig, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from hgrail_bench.cli.main import main

    assert scheduling.budget_warning([tiny_config], workers=2) is None
    huge = tiny_config.model_copy(deep=True)
    huge.protocol.epochs = 100_000_000
    warning = scheduling.budget_warning([huge], workers=2)
    steps = 4 * 100_000_000 * 8 * 70  # runs x epochs x trials x steps
    assert warning is not None and f"up to {steps:,} world steps of training (4 runs" in warning
    years = steps / scheduling.STATED_STEPS_PER_S["kinematic"] / 2 / 3600 / 24 / 365
    assert f"roughly {years:,.0f} years" in warning
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(tiny_config.resolved()))
    argv = ["run", str(config), "--epochs", "100000000", "--workers", "2", "--out", "/proc/nope"]
    assert main(argv) == 2  # the warning comes first, then the folder is refused
    first, second = capsys.readouterr().err.splitlines()
    assert first == warning and "/proc/nope" in second


def test_the_docs_name_seed_files_as_the_runner_writes_them() -> None:
    assert Unit("random", 0).stem == "seed_000" and Unit("random", 12).stem == "seed_012"
    root = Path(__file__).resolve().parents[1]
    for page in [root / "README.md", *sorted((root / "docs").glob("*.md"))]:
        assert "seed_<k>" not in page.read_text(), page  # the files are seed_000.json, ...


def test_a_suite_budget_warning_counts_only_the_systems_selected(
    capsys: pytest.CaptureFixture[str],
) -> None:
    from hgrail_bench.cli.main import main

    argv = ["run", "--suite", "random-test", "--systems", "random", "--epochs", "100000000"]
    assert main([*argv, "--workers", "2", "--out", "/proc/nope"]) == 2
    warning = capsys.readouterr().err.splitlines()[0]
    assert "(100 runs," in warning  # 10 tasks x 10 seeds of one system, not of the suite's five
