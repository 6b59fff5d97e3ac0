"""Experiment configs: YAML, validated on load, every error reported with its field path."""

from __future__ import annotations

import copy
import hashlib
import json
import math
import re
from collections.abc import Callable, Collection, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    SerializerFunctionWrapHandler,
    ValidationError,
    model_serializer,
    model_validator,
)

from ..agents.base import interface_problem, params_problem
from ..envs.backends import BACKENDS, BackendName, camera_backends, camera_model_backends
from ..envs.camera_model import model_digest
from ..envs.layout import MAX_BUTTONS, generate_layout
from ..envs.task import (
    DEFAULT_HOME,
    DEFAULT_POSITIONS,
    PRESET_GRAPHS,
    TRIAL_STEPS,
    TRIALS_PER_EPOCH,
    ButtonTask,
    Graph,
    GraphError,
    Schedule,
)
from ..errors import ConfigError
from .sandbox import outside_top_level
from .systems import code_identity, resolve_system
from .validation import _deep_merge, _first_problem

# YAML and JSON give lists; strict validation wants the tuple itself.
Vec3 = Annotated[
    tuple[float, float, float], BeforeValidator(lambda v: tuple(v) if isinstance(v, list) else v)
]
# A run's units are listed up front: far more seeds than any study uses would not fit.
MAX_SEEDS = 10_000
#: the key of a resolved system entry recording its code
#: (``hgrail_bench.harness.systems.code_identity``)
CODE_KEY = "code"


class StrictModel(BaseModel):
    # strict: `seeds: true` or `epochs: 2.5` is refused rather than read as 1 or 2
    model_config = ConfigDict(extra="forbid", validate_assignment=True, strict=True)


class ScheduleEntry(StrictModel):
    """One change of the world: a new graph, buttons moved, or both."""

    from_epoch: int = Field(ge=0, description="first epoch at which this entry is in force")
    graph: str | dict[str, list[str]] | None = Field(
        default=None,
        description="a preset (G1, G2, independent) or {button: [preconditions]}; left out "
        "(not in the first entry), the graph in force stays",
    )
    buttons: dict[str, Vec3] | None = Field(
        default=None,
        description="button name -> new cap centre (x, y, z) from this epoch on, until moved "
        "again (not in the first entry: starting positions are world.buttons)",
    )

    @model_serializer(mode="wrap")
    def _leave_out_unset(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        # An entry without moves resolves to the dict it always did: config hashes stay.
        data = handler(self)
        for key in ("graph", "buttons"):
            if data.get(key) is None:
                data.pop(key, None)
        return data


class CameraSettings(StrictModel):
    """The robot's ceiling camera (``perception: camera``; ``envs/camera.py``)."""

    width: int = Field(default=160, ge=16, description="image width, pixels")
    height: int = Field(default=160, ge=16, description="image height, pixels")
    rate_hz: float = Field(
        default=5.0, gt=0, description="frames per second, at most the control frequency (5 Hz)"
    )
    fovy: float = Field(default=30.0, gt=0, lt=180, description="vertical field of view, degrees")
    position: Vec3 = Field(default=(0.55, -0.2, 2.2), description="camera position, metres")
    look_at: Vec3 = Field(default=(0.075, -0.2, 0.78), description="where the camera looks")
    missing: Literal["last", "nan"] = Field(
        default="last",
        description="a button not detected: its last detected position (NaN until seen), or NaN",
    )


class LayoutSettings(StrictModel):
    """A generated world (``envs/layout.py``): ``buttons`` colours and table cells drawn from
    ``seed``."""

    buttons: int = Field(ge=1, le=MAX_BUTTONS, description="how many buttons")
    seed: int = Field(default=0, ge=0, description="draws the buttons' colours and cells")

    def generate(self) -> dict[str, tuple[float, float, float]]:
        return generate_layout(self.buttons, self.seed)


class WorldConfig(StrictModel):
    """The button world, shared by both backends."""

    buttons: dict[str, Vec3] = Field(
        default_factory=lambda: dict(DEFAULT_POSITIONS),
        description="button name -> cap centre (x, y, z) in metres, in observation order "
        "(left out with a layout: the layout's)",
    )
    layout: LayoutSettings | None = Field(
        default=None,
        description="a generated world of any size: {buttons: n, seed: s} (envs/layout.py); "
        "left out, world.buttons (the paper's six by default)",
    )
    home: Vec3 = Field(default=DEFAULT_HOME, description="wrist position at every reset")
    workspace_low: Vec3 = Field(default=(-0.15, -0.50, 0.83), description="wrist box, low corner")
    workspace_high: Vec3 = Field(default=(0.30, 0.10, 1.15), description="wrist box, high corner")
    step_size: float = Field(default=0.05, gt=0, description="metres per unit action, per axis")
    press_radius: float = Field(
        default=0.03, gt=0, description="kinematic press: wrist within this distance of a cap"
    )
    schedule: list[ScheduleEntry] = Field(
        default_factory=lambda: [ScheduleEntry(from_epoch=0, graph="G1")],
        description="graphs in force and moves of buttons from the given epochs (a "
        "non-stationary world)",
    )
    decoys: list[str] = Field(
        default_factory=list,
        description="buttons that are nobody's precondition in every graph of the schedule "
        "(distractions, envs/families.py); each is a goal, scored as every button",
    )
    perception: Literal["simulator", "camera", "camera_model"] = Field(
        default="simulator",
        description="simulator: exact distances; camera: the robot's ceiling RGB-D camera's "
        "detections (backend robosuite); camera_model: the twin's model of that camera, "
        "fitted to it (backend kinematic)",
    )
    camera: CameraSettings = Field(
        default_factory=CameraSettings,
        description="the ceiling camera of perception: camera (and of its model)",
    )

    @model_validator(mode="after")
    def _generated_buttons(self) -> WorldConfig:
        if self.layout is None:
            return self
        generated = self.layout.generate()
        if "buttons" not in self.model_fields_set:
            self.__dict__["buttons"] = generated  # not an assignment: no validation loop
        elif self.buttons != generated:
            raise ValueError(
                "world.buttons differs from the world world.layout generates: give one of them"
            )
        return self

    @model_serializer(mode="wrap")
    def _leave_out_defaults(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        # Without the camera (or a layout) a world resolves to the dict it always did: config
        # hashes stay.
        data = handler(self)
        if data.get("layout") is None:
            data.pop("layout", None)
        if not data.get("decoys"):
            data.pop("decoys", None)
        if data.get("perception") == "simulator":
            data.pop("perception")
            default = CameraSettings()
            if data.get("camera") in (default.model_dump(), default.model_dump(mode="json")):
                data.pop("camera")
        return data


class ProtocolConfig(StrictModel):
    """The common protocol: identical budgets for every system."""

    epochs: int = Field(default=500, gt=0, description="training epochs per run")
    trials_per_epoch: int = Field(
        default=TRIALS_PER_EPOCH, gt=0, description="K: trials in an epoch"
    )
    trial_steps: int = Field(
        default=TRIAL_STEPS, gt=0, description="T: steps before a trial times out"
    )
    eval_every: int = Field(default=10, gt=0, description="epochs between evaluations")
    skill_context: Literal["ancestors", "preconditions"] = Field(
        default="ancestors",
        description="skill competence starts with every ancestor of g lit (the reachable "
        "state) or only its direct preconditions",
    )
    checkpoint_every: int = Field(
        default=50, gt=0, description="epochs between checkpoints of an unfinished run"
    )


class MetricsConfig(StrictModel):
    """How curves become numbers."""

    threshold: float = Field(default=0.9, gt=0, le=1, description="level for epochs_to_90")
    final_fraction: float = Field(
        default=0.1, gt=0, le=1, description="final = mean of this last fraction of evaluations"
    )
    bootstrap: int = Field(default=10000, gt=0, description="bootstrap resamples for the CI")


class RunConfig(StrictModel):
    """A benchmark: the world, the protocol, the systems and how many seeds."""

    name: str = Field(default="run", description="experiment name (default run directory)")
    seed: int = Field(default=0, ge=0, description="base seed; run k uses SeedSequence([seed, k])")
    seeds: int = Field(
        default=20, gt=0, le=MAX_SEEDS, description=f"repetitions per system (at most {MAX_SEEDS})"
    )
    backend: BackendName = Field(default="kinematic")
    world: WorldConfig = Field(default_factory=WorldConfig)
    protocol: ProtocolConfig = Field(default_factory=ProtocolConfig)
    metrics: MetricsConfig = Field(default_factory=MetricsConfig)
    systems: dict[str, dict[str, Any]] = Field(
        description="display name -> {type: system (defaults to the name), ...its parameters}"
    )

    def task(self) -> ButtonTask:
        """The :class:`ButtonTask` this config describes (validated already)."""
        names = tuple(self.world.buttons)
        entries = tuple(
            (entry.from_epoch, Graph.from_mapping(names, resolve_graph(entry.graph)))
            for entry in self.world.schedule
            if entry.graph is not None
        )
        moves = tuple(
            (entry.from_epoch, {names.index(name): pos for name, pos in entry.buttons.items()})
            for entry in self.world.schedule
            if entry.buttons
        )
        return ButtonTask(
            names=names,
            positions=np.array([self.world.buttons[name] for name in names], dtype=np.float64),
            home=np.array(self.world.home, dtype=np.float64),
            workspace_low=np.array(self.world.workspace_low, dtype=np.float64),
            workspace_high=np.array(self.world.workspace_high, dtype=np.float64),
            step_size=self.world.step_size,
            press_radius=self.world.press_radius,
            schedule=Schedule(entries, moves),
        )

    def world_options(self) -> dict[str, Any]:
        """The backend options of ``world.perception`` (none for ``simulator``)."""
        if self.world.perception == "simulator":
            return {}
        return {"perception": self.world.perception, "ceiling": self.world.camera.model_dump()}

    def system_type(self, name: str) -> str:
        return str(self.systems[name].get("type", name))

    def system_params(self, name: str) -> dict[str, Any]:
        return {k: v for k, v in self.systems[name].items() if k not in ("type", CODE_KEY)}

    def system_code(self, name: str) -> dict[str, Any] | None:
        """The code identity recorded for system ``name`` (distribution, version, commit)."""
        return self.systems[name].get(CODE_KEY)

    def resolved(self) -> dict[str, Any]:
        """The config as plain data with every default filled in (what a run directory keeps)."""
        return self.model_dump(mode="json")

    def identity(self) -> dict[str, Any]:
        """What :meth:`config_hash` hashes: the resolved config without the systems' code
        identity, so that a new commit of a system's code does not make its runs a new
        experiment."""
        data = self.resolved()
        for system in data["systems"].values():
            system.pop(CODE_KEY, None)
        if self.world.perception == "camera_model":  # the fitted figures are the world's
            data["world"]["camera_model_fit"] = model_digest()
        return data

    def config_hash(self) -> str:
        """Hash of the experiment (:meth:`identity`)."""
        canonical = json.dumps(self.identity(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(canonical.encode()).hexdigest()[:16]


def first_difference(a: Any, b: Any, path: str = "") -> str | None:
    """The dotted path of the first place where two pieces of plain data differ, or ``None``."""
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b), key=str):
            where = f"{path}.{key}" if path else str(key)
            if key not in a or key not in b:
                return where
            found = first_difference(a[key], b[key], where)
            if found is not None:
                return found
        return None
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return path or "(top)"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            found = first_difference(x, y, f"{path}.{i}" if path else str(i))
            if found is not None:
                return found
        return None
    return None if a == b else (path or "(top)")


def protocol_part(config: RunConfig, with_metrics: bool = True) -> dict[str, Any]:
    """What must be equal for two runs' numbers to be comparable: the backend, the world (graphs
    and schedule included), the protocol and, for stored summaries, the metric settings."""
    resolved = config.resolved()
    keys = ["backend", "world", "protocol"] + (["metrics"] if with_metrics else [])
    return {key: resolved[key] for key in keys}


def resolve_graph(spec: str | Mapping[str, Sequence[str]]) -> Mapping[str, Sequence[str]]:
    if isinstance(spec, str):
        if spec not in PRESET_GRAPHS:
            raise GraphError(f"unknown preset graph {spec!r} (known: {', '.join(PRESET_GRAPHS)})")
        return PRESET_GRAPHS[spec]
    return spec


def _check_layout(
    world: WorldConfig,
    layout: Mapping[str, Vec3],
    where: Callable[[str], str],
    moved: Collection[str] | None = None,
) -> None:
    """Refuse button layouts that make the task degenerate or impossible: two caps that one
    press could both reach (coincident, or within twice the press radius) and caps the wrist
    cannot reach inside the workspace box. With ``moved``, only those buttons are checked
    (against every other): the rest of the layout was checked before they moved. ``where``
    names the field of a button."""
    names = list(layout)
    positions = np.array([layout[name] for name in names], dtype=np.float64)
    low, high = np.array(world.workspace_low), np.array(world.workspace_high)
    radius = world.press_radius
    checked = set(names) if moved is None else set(moved)
    for i, name in enumerate(names):
        outside = float(np.linalg.norm(positions[i] - np.clip(positions[i], low, high)))
        if name in checked and outside >= radius:
            raise ConfigError(
                where(name),
                f"{outside:.3f} m outside the workspace box, beyond the press radius "
                f"({radius:g} m): the wrist cannot reach it",
            )
        for j in range(i):
            if name not in checked and names[j] not in checked:
                continue
            subject, other = (name, names[j]) if name in checked else (names[j], name)
            gap = float(np.linalg.norm(positions[i] - positions[j]))
            if gap == 0:
                raise ConfigError(where(subject), f"at the same position as {other}")
            if gap < 2 * radius:
                raise ConfigError(
                    where(subject),
                    f"{gap:.3f} m from {other}, closer than twice the press radius "
                    f"({2 * radius:g} m): one press could reach both",
                )


def _check_moves(
    world: WorldConfig, layout: dict[str, Vec3], moves: Mapping[str, Vec3], path: str
) -> None:
    """Refuse a move of no button, of an unknown one, or to where it already is, and a
    layout after the move that :func:`_check_layout` refuses; then apply it to ``layout``."""
    if not moves:
        raise ConfigError(path, "moves no button: name at least one (or leave buttons out)")
    for name, position in moves.items():
        if name not in layout:
            known = ", ".join(layout)
            raise ConfigError(f"{path}.{name}", f"unknown button {name!r} (known: {known})")
        if tuple(position) == tuple(layout[name]):
            where = ", ".join(f"{v:g}" for v in position)
            raise ConfigError(
                f"{path}.{name}", f"is already at ({where}): a move must change its position"
            )
    layout.update(moves)
    _check_layout(world, layout, lambda name: f"{path}.{name}", moved=moves)


def _check_schedule(world: WorldConfig) -> None:
    names = tuple(world.buttons)
    if not world.schedule:
        raise ConfigError("world.schedule", "needs at least one entry")
    if world.schedule[0].from_epoch != 0:
        raise ConfigError("world.schedule.0.from_epoch", "the first graph must start at epoch 0")
    layout = dict(world.buttons)
    for i, entry in enumerate(world.schedule):
        if i and entry.from_epoch <= world.schedule[i - 1].from_epoch:
            raise ConfigError(
                f"world.schedule.{i}.from_epoch",
                f"{entry.from_epoch} is not after {world.schedule[i - 1].from_epoch} "
                "(the schedule must be in increasing order)",
            )
        if entry.graph is None and i == 0:
            raise ConfigError("world.schedule.0.graph", "the first entry needs a graph")
        if entry.graph is not None:
            try:
                Graph.from_mapping(names, resolve_graph(entry.graph))
            except GraphError as error:
                raise ConfigError(f"world.schedule.{i}.graph", str(error)) from None
        if entry.buttons is not None:
            if i == 0:
                raise ConfigError(
                    "world.schedule.0.buttons",
                    "the first entry moves no button: starting positions are world.buttons",
                )
            _check_moves(world, layout, entry.buttons, f"world.schedule.{i}.buttons")
        elif entry.graph is None:
            raise ConfigError(
                f"world.schedule.{i}", "changes nothing: give a graph, buttons to move, or both"
            )


def _check_decoys(world: WorldConfig) -> None:
    """Refuse a decoy that is no button, is named twice, or is some button's precondition in
    some graph of the schedule (a decoy stays one across every change)."""
    names = tuple(world.buttons)
    if not world.decoys:
        return
    for i, decoy in enumerate(world.decoys):
        if decoy not in names:
            known = ", ".join(names)
            raise ConfigError(f"world.decoys.{i}", f"unknown button {decoy!r} (known: {known})")
        if decoy in world.decoys[:i]:
            raise ConfigError(f"world.decoys.{i}", f"{decoy!r} is named twice")
    columns = [names.index(decoy) for decoy in world.decoys]
    for i, entry in enumerate(world.schedule):
        if entry.graph is None:
            continue
        graph = Graph.from_mapping(names, resolve_graph(entry.graph))
        for column in columns:
            if needs := np.flatnonzero(graph.preconditions[:, column]).tolist():
                raise ConfigError(
                    f"world.schedule.{i}.graph",
                    f"{names[column]!r} is a decoy (world.decoys) but a precondition of "
                    f"{names[needs[0]]!r}: a decoy is nobody's precondition",
                )


def _check_world(world: WorldConfig) -> None:
    if not world.buttons:
        raise ConfigError("world.buttons", "at least one button is needed")
    if world.layout is not None and "schedule" not in world.model_fields_set:
        named = ", ".join(world.buttons)
        raise ConfigError(
            "world.schedule",
            f"a generated world (world.layout) needs its graphs: its buttons are {named}",
        )
    for axis in range(3):
        if world.workspace_low[axis] >= world.workspace_high[axis]:
            raise ConfigError("world.workspace_low", "must be below workspace_high on every axis")
    _check_layout(world, world.buttons, lambda name: f"world.buttons.{name}")
    _check_schedule(world)
    _check_decoys(world)


def _sandboxed_system(kind: str, raw: dict[str, Any], name: str, field: str) -> dict[str, Any]:
    """An outside system's resolved entry, read in a sandbox (``harness/sandbox.py``): its
    module is imported only there; its commit is read here from its package's files."""
    from .isolation import sandbox_declarations
    from .sandbox import outside_paths
    from .systems import commit_of

    declared = sandbox_declarations(kind, raw, field=field, where=("systems", name), merge=True)
    paths = outside_paths(kind)
    commit = None
    if paths:  # a package's __init__.py, or a single module's file
        commit = commit_of(paths[0] / "__init__.py" if paths[0].is_dir() else paths[0])
    code = {**declared["code"], "commit": commit}
    return {"type": kind, CODE_KEY: code, **declared["params"]}


def _check_systems(config: RunConfig, sandboxed: bool = False) -> dict[str, dict[str, Any]]:
    if not config.systems:
        raise ConfigError("systems", "name at least one system")
    resolved: dict[str, dict[str, Any]] = {}
    for name, raw in config.systems.items():
        raw = dict(raw or {})
        kind = str(raw.pop("type", name))
        raw.pop(CODE_KEY, None)  # recorded from the code in use, never read
        field = f"systems.{name}.type" if name != kind else f"systems.{name}"
        if sandboxed and outside_top_level(kind) not in (None, "hgrail_bench"):
            resolved[name] = _sandboxed_system(kind, raw, name, field)
            continue
        cls = resolve_system(kind, field)
        if (problem := interface_problem(cls) or params_problem(cls)) is not None:
            raise ConfigError(field, problem)
        try:
            # Partial nested settings keep the system's own defaults for the other fields
            # (H-GRAIL's sub-goal selector is not a plain QParams()).
            defaults = cls.Params().model_dump()
            params = cls.Params.model_validate(_deep_merge(defaults, raw), strict=True)
        except ValidationError as error:
            raise _first_problem(error, ("systems", name)) from None
        dumped = params.model_dump(mode="json")
        if (where := _non_finite(params.model_dump())) is not None:
            # JSON would store it as null, which no re-run could read back
            raise ConfigError(f"systems.{name}.{where}", "expected a finite number")
        resolved[name] = {"type": kind, CODE_KEY: code_identity(cls), **dumped}
    return resolved


def _non_finite(value: Any, path: str = "") -> str | None:
    """The dotted path of the first infinite or NaN float in ``value``, or ``None``."""
    if isinstance(value, float) and not math.isfinite(value):
        return path or "value"
    if isinstance(value, Mapping):
        items: Iterable[tuple[Any, Any]] = value.items()
    elif isinstance(value, (list, tuple)):
        items = enumerate(value)
    else:
        return None
    for key, item in items:
        if (found := _non_finite(item, f"{path}.{key}" if path else str(key))) is not None:
            return found
    return None


def parse_config(
    data: Mapping[str, Any], resolve_systems: bool = True, sandboxed: bool = False
) -> RunConfig:
    """Validate raw data into a :class:`RunConfig` with every system's defaults filled in.

    :param resolve_systems: resolve each system's type (importing its module) and validate
        its parameters; ``False`` reads an already resolved config (a run directory's) to
        report on it, importing nothing it names.
    :param sandboxed: resolve every system that is not built in inside a sandbox
        (``harness/sandbox.py``, as isolated runs run it), so that this process imports none
        of its code.
    """
    try:
        config = RunConfig.model_validate(data)
    except ValidationError as error:
        raise _first_problem(error, model=RunConfig) from None
    _check_world(config.world)
    if config.world.perception == "camera" and config.backend not in camera_backends():
        robot = " or ".join(camera_backends())
        other = "the twin's" if BACKENDS[config.backend].twin else f"the {config.backend} backend's"
        raise ConfigError(
            "world.perception", f"camera is the robot's (backend: {robot}), not {other}"
        )
    if config.world.perception == "camera_model":
        _check_camera_model(config)
    if config.world.perception == "camera":
        # late: OpenCV and the robot's module (robosuite), which a camera run loads anyway
        from ..envs.baxter import DIM
        from ..envs.camera import indistinct_colours

        if (problem := indistinct_colours(tuple(config.world.buttons), DIM)) is not None:
            raise ConfigError("world.buttons", f"{problem}: choose other buttons")
    if resolve_systems:
        config.systems = _check_systems(config, sandboxed)
    return config


def _check_camera_model(config: RunConfig) -> None:
    """``world.perception: camera_model`` on a backend with the model, at its frame rate."""
    if config.backend not in camera_model_backends():
        twin = " or ".join(camera_model_backends())
        raise ConfigError(
            "world.perception",
            f"camera_model is the twin's model of the robot's camera (backend: {twin}), "
            f"not the {config.backend} backend's (the robot's own: camera)",
        )
    if config.world.camera.rate_hz != CameraSettings().rate_hz:
        raise ConfigError(
            "world.camera.rate_hz",
            f"the camera model draws a frame every control step ({CameraSettings().rate_hz:g} "
            f"Hz), not {config.world.camera.rate_hz:g}",
        )


class DuplicateKeyError(yaml.YAMLError):
    """A mapping that names one key twice (PyYAML would keep the last one silently)."""


class _ConfigLoader(yaml.SafeLoader):
    """PyYAML's safe loader, refusing duplicate keys, and reading ``1e-3`` as a number as
    YAML 1.2 does (PyYAML's YAML 1.1 reads it as a string, which strict validation refuses)."""


def _construct_mapping(loader: _ConfigLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    loader.flatten_mapping(node)
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=True)
        line = key_node.start_mark.line + 1
        if isinstance(key, str | int | float | bool) and key in seen:
            raise DuplicateKeyError(
                f"line {line}: duplicate key {key!r} (first on line {seen[key]})"
            )
        seen.setdefault(key, line)
    return loader.construct_mapping(node, deep=True)


_ConfigLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_ConfigLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?[0-9][0-9_]*(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"),
)


def parse_yaml(text: str) -> Any:
    """YAML as configs are read: duplicate keys refused (:class:`DuplicateKeyError`)."""
    return yaml.load(text, Loader=_ConfigLoader)


def _section_defaults() -> dict[str, Any]:
    """What a section left out of a config holds: its defaults, as plain data."""
    return {
        "world": WorldConfig().model_dump(mode="json"),
        "protocol": ProtocolConfig().model_dump(mode="json"),
        "metrics": MetricsConfig().model_dump(mode="json"),
    }


def _child(container: Any, part: str) -> Any:
    """``container[part]`` of plain data (a list index as digits), or ``None``."""
    if isinstance(container, dict):
        return container.get(part)
    if isinstance(container, list) and part.isdigit() and int(part) < len(container):
        return container[int(part)]
    return None


def apply_override(data: dict[str, Any], assignment: str) -> None:
    """Apply ``dotted.key=value`` (value parsed as YAML) to nested raw config data.

    A key the config leaves out starts from its default, so ``world.schedule.0.graph=G2``
    edits the default schedule of a config that has none.
    """
    key, sep, text = assignment.partition("=")
    if not sep or not key:
        raise ConfigError("--set", f"expected dotted.key=value, got {assignment!r}")
    parts = key.split(".")
    node: Any = data
    default: Any = _section_defaults()
    for i, part in enumerate(parts[:-1]):
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                where = ".".join(parts[: i + 1])
                raise ConfigError(where, f"no such list index (it has {len(node)} entries)")
            node, default = node[int(part)], _child(default, part)
            continue
        if not isinstance(node, dict):
            raise ConfigError(".".join(parts[:i]), "is not a mapping")
        if part not in node:
            start = _child(default, part)
            node[part] = copy.deepcopy(start) if isinstance(start, dict | list) else {}
        node, default = node[part], _child(default, part)
    try:
        value = parse_yaml(text) if text else ""
    except yaml.YAMLError:
        raise ConfigError("--set", f"{key}: the value {text!r} is not valid YAML") from None
    last = parts[-1]
    if isinstance(node, list):
        if not last.isdigit() or int(last) >= len(node):
            raise ConfigError(key, f"no such list index (it has {len(node)} entries)")
        node[int(last)] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        raise ConfigError(".".join(parts[:-1]), "is not a mapping")


def load_config(
    path: str | Path, overrides: Sequence[str] = (), sandboxed: bool = False
) -> RunConfig:
    """Read a YAML config, apply ``--set`` overrides, validate (``sandboxed``: see
    :func:`parse_config`)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as error:
        raise ConfigError("", f"cannot read config {path}: {error.strerror}") from None
    try:
        data = parse_yaml(text)
    except DuplicateKeyError as error:
        raise ConfigError("", f"{path} {error}") from None
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark else ""
        raise ConfigError("", f"{path} is not valid YAML{where}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError("", f"{path} must hold a mapping at the top level")
    data.setdefault("name", path.stem)
    for assignment in overrides:
        apply_override(data, assignment)
    return parse_config(data, sandboxed=sandboxed)
