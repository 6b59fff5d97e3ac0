"""State files without pickle (``state_io.py``): every built-in system's state round-trips
exactly, resumed runs equal uninterrupted ones, and a crafted file is refused without running
anything it names (each crafted payload would create a file; the file never appears)."""

from __future__ import annotations

import io
import json
import pickle
import subprocess
import sys
import zipfile
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from test_grail_sb3 import TINY_PARAMS as SKILL_SYSTEMS_PARAMS
from test_sb3 import TINY_PARAMS as FLAT_SB3_PARAMS

from hgrail_bench.agents.registry import SYSTEMS
from hgrail_bench.cli.main import main
from hgrail_bench.errors import UserError
from hgrail_bench.harness.config import RunConfig, parse_config
from hgrail_bench.harness.evaluate import evaluate_run
from hgrail_bench.harness.protocol import UnitRun
from hgrail_bench.harness.run_dir import RunDir, Unit
from hgrail_bench.harness.runner import _resumed_epochs
from hgrail_bench.harness.state_io import (
    SKELETON,
    StateFileError,
    load_state,
    save_state,
    state_bytes,
    state_from_bytes,
    system_modules,
)

#: tiny settings of the systems whose defaults are too big for a test
TINY_PARAMS: dict[str, dict[str, Any]] = {
    **FLAT_SB3_PARAMS,
    **{name: params for name, params in SKILL_SYSTEMS_PARAMS.items() if name in SYSTEMS},
}
THIS_MODULE = frozenset({__name__})


def tiny(system: str, epochs: int, **protocol: int) -> RunConfig:
    return parse_config(
        {
            "seeds": 1,
            "protocol": {
                "epochs": epochs,
                "trials_per_epoch": 3,
                "trial_steps": 12,
                "eval_every": 2,
                **protocol,
            },
            "systems": {system: TINY_PARAMS.get(system, {})},
        }
    )


def difference(a: Any, b: Any, where: str = "state") -> str | None:
    """Where ``a`` and ``b`` first differ, in value or in exact type; ``None`` if nowhere."""
    import torch

    if type(a) is not type(b):
        return f"{where}: {type(a).__name__} vs {type(b).__name__}"
    if isinstance(a, (dict, list, tuple)):
        return _container_difference(a, b, where)
    if isinstance(a, np.random.Generator):
        return difference(a.bit_generator.state, b.bit_generator.state, where)
    if isinstance(a, torch.Tensor):
        same = a.dtype == b.dtype and a.requires_grad == b.requires_grad and torch.equal(a, b)
        return None if same else where
    if isinstance(a, np.ndarray):
        same = a.dtype == b.dtype and np.array_equal(a, b, equal_nan=a.dtype.kind in "fc")
        return None if same and a.shape == b.shape else where
    if hasattr(a, "model_fields_set") and a.model_fields_set != b.model_fields_set:
        return f"{where}: fields set"
    if hasattr(a, "__dict__") and not isinstance(a, type):
        return difference(vars(a), vars(b), f"{where}.")
    if isinstance(a, float) and np.isnan(a):
        return None if np.isnan(b) else where
    return None if a == b else f"{where}: {a!r} vs {b!r}"


def _container_difference(a: Any, b: Any, where: str) -> str | None:
    if len(a) != len(b) or (isinstance(a, dict) and list(a) != list(b)):
        return f"{where}: keys or length"
    if type(a) is OrderedDict and (found := difference(vars(a), vars(b), where)):
        return found
    pairs = a.items() if isinstance(a, dict) else enumerate(a)
    values = b if isinstance(b, dict) else dict(enumerate(b))
    return next((d for k, v in pairs if (d := difference(v, values[k], f"{where}[{k!r}]"))), None)


@pytest.mark.parametrize("system", list(SYSTEMS))
def test_every_builtin_system_state_round_trips_exactly(system: str, tmp_path: Path) -> None:
    run = UnitRun(tiny(system, 2), system, 0)
    run.run()
    state = {**run.final_agent_state(), "records": run.records}
    path = tmp_path / "state.npz"
    save_state(path, state, run.state_modules)
    assert zipfile.is_zipfile(path) and not path.read_bytes().startswith(b"\x80")
    assert difference(state, load_state(path, run.state_modules)) is None
    assert state_bytes(state, run.state_modules) == path.read_bytes()  # same state, same bytes
    with np.load(path, allow_pickle=False) as arrays:  # a plain .npz beside its JSON
        assert json.loads(arrays[SKELETON])["state"]["records"]["system"] == system


@pytest.mark.parametrize("system", ["hgrail", "flat_sac", "hgrail_sac"])
def test_a_resumed_run_equals_an_uninterrupted_one(system: str, tmp_path: Path) -> None:
    config = tiny(system, 6, checkpoint_every=3)
    straight = UnitRun(config, system, 0).run()
    checkpoint = tmp_path / "unit.npz"
    UnitRun(config, system, 0, checkpoint).run()  # leaves the epoch-3 checkpoint behind
    assert load_state(checkpoint, part="records")["epochs_done"] == 3
    resumed = UnitRun(config, system, 0, checkpoint)
    assert resumed.records["epochs_done"] == 3
    assert json.dumps(resumed.run(), sort_keys=True) == json.dumps(straight, sort_keys=True)


def test_an_isolated_agent_checkpoints_as_a_state_file_too(tmp_path: Path) -> None:
    config = tiny("hgrail", 6, checkpoint_every=3)
    straight = UnitRun(config, "hgrail", 0).run()
    checkpoint = tmp_path / "unit.npz"
    UnitRun(config, "hgrail", 0, checkpoint, isolated=True).run()
    (inner,) = load_state(checkpoint)["agent"].values()  # the child's state, opaque here
    assert zipfile.is_zipfile(io.BytesIO(inner))
    resumed = UnitRun(config, "hgrail", 0, checkpoint, isolated=True).run()
    assert json.dumps(resumed, sort_keys=True) == json.dumps(straight, sort_keys=True)


def test_types_are_kept_exactly() -> None:
    state = {
        "tuple": (1, (2.5, "x"), None),
        7: {(1, 2): np.float32(0.1), np.int64(3): b"\x00\xff", "$": "not a kind"},
        "floats": [-0.0, float("inf"), float("nan"), 1e-310],
        "ints": [2**70, -(2**63)],
        "scalars": [np.float64(1 / 3), np.bool_(True), np.uint8(255)],
        "dtype": np.dtype([("a", "<f4"), ("b", "<i8", (2,))]),
        "sets": [{1, 2}, frozenset({"a"})],
        "ordered": OrderedDict(b=1, a=2),
        "arrays": [np.arange(6, dtype=np.int16).reshape(2, 3).T, np.zeros((0, 2))],
        "generators": [np.random.default_rng(5), np.random.Generator(np.random.MT19937(3))],
    }
    back = state_from_bytes(state_bytes(state))
    assert difference(state, back) is None
    assert back["generators"][0].random() == state["generators"][0].random()


class Tripwire:
    """Creates ``marker`` if any of its code runs: constructing or unpickling it."""

    marker: Path | None = None

    def __init__(self) -> None:
        self._trip()

    def __setstate__(self, state: dict[str, Any]) -> None:
        self._trip()

    def _trip(self) -> None:
        if Tripwire.marker is not None:
            Tripwire.marker.touch()


def test_allowed_classes_are_rebuilt_without_running_their_code(tmp_path: Path) -> None:
    Tripwire.marker = marker = tmp_path / "ran"
    try:
        obj = Tripwire.__new__(Tripwire)
        obj.x = np.arange(3)
        data = state_bytes({"obj": obj}, THIS_MODULE)
        back = state_from_bytes(data, THIS_MODULE)["obj"]
        assert type(back) is Tripwire and back.x.tolist() == [0, 1, 2]
        assert not marker.exists()
        with pytest.raises(StateFileError, match="neither the system's nor hgrail_bench's"):
            state_from_bytes(data)  # not the resumed system's module: refused
    finally:
        Tripwire.marker = None


def crafted(state_node: Any, members: dict[str, bytes] | None = None) -> bytes:
    """A state file whose skeleton is ``state_node`` (written by hand, not by state_io)."""
    skeleton = {"format": "hgrail-bench state", "version": 1, "state": state_node}
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        archive.writestr(SKELETON, json.dumps(skeleton))
        for name, data in (members or {}).items():
            archive.writestr(name, data)
    return buffer.getvalue()


class Payload:
    """Unpickled, it runs ``command`` (which creates a file)."""

    def __init__(self, command: list[str]) -> None:
        self.command = command

    def __reduce__(self) -> tuple[Any, ...]:
        return (subprocess.call, (self.command,), None, None, None)


def touch_command(marker: Path) -> list[str]:
    return [sys.executable, "-c", f"open({str(marker)!r}, 'w')"]


def payloads(marker: Path) -> list[bytes]:
    """Files that would create ``marker`` if a reader called what they name."""
    command = touch_command(marker)
    shell = f"touch {marker}"
    objects = [
        {"$": "object", "class": "os:system", "vars": {"command": shell}},
        {"$": "object", "class": "builtins:eval", "vars": {"source": f"open({str(marker)!r},'w')"}},
        {"$": "object", "class": "subprocess:Popen", "vars": {"args": command}},
        {"$": "model", "class": "subprocess:Popen", "fields": {"args": command}, "fields_set": []},
        {"$": "object", "class": "hgrail_bench.agents.base:np.save", "vars": {}},
        {"$": "object", "class": "hgrail_bench.agents.no_such_module:X", "vars": {}},
        {"$": "generator", "state": {"bit_generator": "os.system", "state": shell}},
        {
            "$": "tensor",
            "npy": "0.npy",
            "dtype": "load",
            "requires_grad": False,
            "parameter": False,
        },
        {"$": "system", "command": shell},
    ]
    object_array = io.BytesIO()
    np.save(object_array, np.array([Payload(command)]), allow_pickle=True)
    return [
        *(crafted({"agent": node}, {"0.npy": b""}) for node in objects),
        crafted({"agent": {"$": "array", "npy": "0.npy"}}, {"0.npy": object_array.getvalue()}),
        pickle.dumps({"agent": Payload(command)}),
        b"not a zip",
    ]


def test_crafted_state_files_are_refused_and_run_nothing(tmp_path: Path) -> None:
    marker = tmp_path / "ran"
    path = tmp_path / "crafted.npz"
    for data in payloads(marker):
        path.write_bytes(data)
        with pytest.raises(StateFileError) as refused:
            load_state(path, system_modules(SYSTEMS["random"]))
        assert str(path) in str(refused.value) and "\n" not in str(refused.value)
        assert not marker.exists()
    # the harm was real: unpickling the last payload does create the marker
    pickle.loads(payloads(marker)[-2])
    assert marker.exists()


def test_a_crafted_checkpoint_is_refused_by_a_resumed_run(tmp_path: Path) -> None:
    marker = tmp_path / "ran"
    checkpoint = tmp_path / "unit.npz"
    for data in payloads(marker):
        checkpoint.write_bytes(data)
        with pytest.raises(StateFileError):
            UnitRun(tiny("random", 2), "random", 0, checkpoint)
        assert not marker.exists()


@pytest.fixture
def finished_run(tmp_path: Path, tiny_data: dict[str, Any]) -> tuple[Path, list[str]]:
    tiny_data.update(seeds=1, systems={"random": {}})
    tiny_data["protocol"].update(epochs=2, eval_every=1)
    config = tmp_path / "tiny.yaml"
    config.write_text(yaml.safe_dump(tiny_data))
    out = tmp_path / "run"
    argv = ["run", str(config), "--out", str(out), "--workers", "1", "--quiet"]
    assert main(argv) == 0
    return out, argv


def test_pickles_of_older_versions_are_refused_by_run_and_evaluate(
    finished_run: tuple[Path, list[str]], capsys: pytest.CaptureFixture[str]
) -> None:
    out, argv = finished_run
    run_dir, unit = RunDir(out), Unit("random", 0)
    marker = out / "ran"
    old_pickle = pickle.dumps({"records": {"epochs_done": 1}, "x": Payload(touch_command(marker))})
    # a final agent of an older version: evaluate refuses, naming the file and what to do
    run_dir.final_agent(unit).unlink()
    old_agent = run_dir.final_agent(unit).with_suffix(".pkl")
    old_agent.write_bytes(old_pickle)
    assert main(["evaluate", str(out)]) == 2
    message = capsys.readouterr().err.strip()
    assert str(old_agent) in message and "rerun" in message and "\n" not in message
    with pytest.raises(UserError, match="pickle format of older versions"):
        evaluate_run(out)
    # an unfinished seed's checkpoint of an older version: the resumed run refuses
    run_dir.raw(unit).unlink()
    old_checkpoint = run_dir.checkpoint(unit).with_suffix(".pkl")
    old_checkpoint.parent.mkdir(parents=True, exist_ok=True)
    old_checkpoint.write_bytes(old_pickle)
    assert main(argv) == 2
    message = capsys.readouterr().err.strip()
    assert str(old_checkpoint) in message and "delete it" in message and "\n" not in message
    assert not marker.exists()
    # a pickle where this version's checkpoint goes: refused before any work, never opened
    run_dir.checkpoint(unit).write_bytes(old_pickle)
    with pytest.raises(UserError, match="is a pickle, which is never opened"):
        _resumed_epochs(run_dir, unit)
    assert not marker.exists()


def test_what_a_state_file_cannot_keep_is_refused_when_written() -> None:
    shared = [1, 2]
    for state, why in [
        ({"f": lambda x: x}, r"state\['f'\]: a builtins.function cannot be kept"),
        ({"a": shared, "b": shared}, r"state\['b'\] is the same object as state\['a'\]"),
        ({"o": Payload([])}, "neither the system's nor hgrail_bench's"),
        ({"o": np.array([object()])}, "an array of Python objects"),
    ]:
        with pytest.raises(StateFileError, match=why):
            state_bytes(state)


def test_a_numpy_state_needs_no_torch() -> None:
    code = (
        "import sys, numpy as np; "
        "from hgrail_bench.harness.state_io import state_bytes, state_from_bytes;"
        "s = state_from_bytes(state_bytes({'rng': np.random.default_rng(1), 'a': np.ones(2)}));"
        "assert 'torch' not in sys.modules, 'torch imported'"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
