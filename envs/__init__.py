"""The button world: task logic, backends and the Gymnasium environments."""

from gymnasium.envs.registration import register, registry

from .backends import BACKENDS
from .gym_env import ButtonsEnv, make_world
from .kinematic import KinematicWorld
from .robosuite_quiet import quiet_robosuite_startup
from .task import (
    EPOCH_STEPS,
    PRESET_GRAPHS,
    TRIALS_PER_EPOCH,
    ButtonTask,
    Graph,
    GraphError,
    Schedule,
    apply_presses,
)
from .world import Perception, World, observation_size

quiet_robosuite_startup()  # before any robosuite import (the robot backend, bench_robot)

for _backend, _spec in BACKENDS.items():
    if f"hgrail_bench/{_spec.gym_id}" not in registry:
        register(
            id=f"hgrail_bench/{_spec.gym_id}",
            entry_point="hgrail_bench.envs.gym_env:ButtonsEnv",
            kwargs={"backend": _backend},
            max_episode_steps=EPOCH_STEPS,
        )
if "hgrail_bench/ButtonOptions-v0" not in registry:
    register(
        id="hgrail_bench/ButtonOptions-v0",
        entry_point="hgrail_bench.envs.options:ButtonOptionsEnv",
        max_episode_steps=TRIALS_PER_EPOCH,  # K trials: one epoch
    )

__all__ = [
    "PRESET_GRAPHS",
    "ButtonTask",
    "ButtonsEnv",
    "Graph",
    "GraphError",
    "KinematicWorld",
    "Perception",
    "Schedule",
    "World",
    "apply_presses",
    "make_world",
    "observation_size",
]
