"""The NumPy MLP, the world model and the utility-model skills."""

import numpy as np
import pytest

from hgrail_bench import kernels as switch
from hgrail_bench.agents.mlp import BETA1, BETA2, MLP
from hgrail_bench.agents.utility import UtilityParams, UtilitySkills
from hgrail_bench.agents.world_model import WorldModel, WorldModelParams
from hgrail_bench.envs.kinematic import KinematicWorld
from hgrail_bench.envs.task import ButtonTask


def test_mlp_gradient_matches_finite_differences() -> None:
    rng = np.random.default_rng(0)
    net = MLP(3, 4, 2, "sigmoid", lr=1e-3, rng=rng)
    x, y = rng.normal(size=(5, 3)), rng.uniform(size=(5, 2))
    w = net.params[0][0]
    before = w.copy()

    def loss() -> float:
        return float(np.mean((net(x) - y) ** 2))

    eps = 1e-6
    w[1, 2] += eps
    up = loss()
    w[1, 2] -= 2 * eps
    down = loss()
    w[1, 2] += eps
    numeric = (up - down) / (2 * eps)
    net.fit_batch(x, y)
    # Adam's first step moves every weight by lr against the sign of its gradient.
    assert np.sign(before[1, 2] - w[1, 2]) == np.sign(numeric)
    assert abs(before[1, 2] - w[1, 2]) == pytest.approx(1e-3, rel=1e-3)


def test_adam_steps_are_the_scalar_formula_and_count_like_adam_step() -> None:
    one, many = (MLP(2, 4, 1, "linear", lr=3e-3, rng=np.random.default_rng(0)) for _ in "ab")
    for t in range(1, 2500):  # past the table's first size, so it grows once
        assert one.adam_step(0) == 3e-3 * np.sqrt(1.0 - BETA2**t) / (1.0 - BETA1**t)
    sizes = np.concatenate([many.adam_steps(0, 8) for _ in range(312)] + [many.adam_steps(0, 3)])
    reference = MLP(2, 4, 1, "linear", lr=3e-3, rng=np.random.default_rng(0))
    assert [float(s) for s in sizes] == [reference.adam_step(0) for _ in range(2499)]
    assert many.updates[0] == one.updates[0] == 2499


def test_mlp_members_are_independent_and_forward_agrees() -> None:
    rng = np.random.default_rng(1)
    net = MLP(2, 8, 1, "linear", lr=1e-2, rng=rng, members=3)
    x = rng.normal(size=(64, 2))
    other = net.params[0][2].copy()
    for _ in range(300):
        loss = net.fit_batch(x, x[:, :1] - x[:, 1:], member=1)
    assert loss < 0.01
    assert np.array_equal(net.params[0][2], other)
    batch = np.stack([x[:4], x[:4]])
    out = net.forward(batch, np.array([1, 2]))
    assert out[0] == pytest.approx(net(x[:4], 1))
    assert out[1] == pytest.approx(net(x[:4], 2))


def test_world_model_learns_distance_changes() -> None:
    task = ButtonTask.default("independent")
    world = KinematicWorld(task, 1)
    rng = np.random.default_rng(2)
    model = WorldModel(task.n, task.step_size, WorldModelParams(train_steps=50), rng)
    p = world.reset()
    for t in range(3000):
        a = rng.uniform(-1, 1, 3)
        q, _ = world.step(a[None])
        model.add(p.distances[0], a, q.distances[0])
        p = world.reset() if t % 70 == 69 else q
        if t % 10 == 9:
            model.train(rng)
    a = rng.uniform(-1, 1, (1, 16, 3))
    p = world.reset()
    predicted = model.predict(p.distances, a)
    truth = np.linalg.norm(
        task.positions[None] - (p.wrist + a[0] * task.step_size)[:, None], axis=2
    )
    assert np.sqrt(np.mean((predicted[0] - truth) ** 2)) < 0.02  # metres


def test_trace_labels_rise_exponentially() -> None:
    skills = UtilitySkills(
        2, False, UtilityParams(trace_length=3, trace_floor=0.01), np.random.default_rng(0)
    )
    assert skills.trace_labels(3) == pytest.approx([0.01, 0.1, 1.0])
    assert skills.trace_labels(2) == pytest.approx([0.1, 1.0])


def test_learn_stores_traces_and_anti_traces() -> None:
    rng = np.random.default_rng(3)
    skills = UtilitySkills(2, True, UtilityParams(trace_length=4, train_steps=1), rng)
    inputs = rng.uniform(size=(10, 4))
    skills.learn(0, inputs, False, rng)
    assert skills.neg_size[0] == 4 and skills.pos_size[0] == 0 and not skills.has_traces(0)
    skills.learn(0, inputs, True, rng)
    assert skills.pos_size[0] == 4 and skills.has_traces(0)
    assert skills.pos_x[0, :4] == pytest.approx(inputs[-4:])
    assert not np.isnan(skills.loss[0])


def test_skill_moves_towards_high_utility(monkeypatch: pytest.MonkeyPatch) -> None:
    """A skill whose traces rise towards a point chooses candidates that approach it."""
    # The NumPy path: it asks model.predict, which the test replaces by the exact model (the
    # compiled one predicts with the model's weights in its kernel).
    monkeypatch.setattr(switch, "_active", "numpy")
    task = ButtonTask.default("independent")
    rng = np.random.default_rng(4)
    skills = UtilitySkills(task.n, False, UtilityParams(train_steps=400), rng)
    model = WorldModel(task.n, task.step_size, WorldModelParams(), rng)
    # An exact world model for the test: the true next distances.
    world = KinematicWorld(task, 1)
    p = world.reset()
    goal = 1
    d = p.distances[0]
    # Synthetic trace: perceptions along a straight line from home to the goal button.
    path = np.linspace(p.wrist[0], task.positions[goal], 12)
    inputs = np.linalg.norm(task.positions[None] - path[:, None], axis=2) / 0.2
    skills.learn(goal, inputs, True, rng)
    wrist = p.wrist[0]

    def exact(distances: np.ndarray, actions: np.ndarray) -> np.ndarray:
        moved = wrist + actions * task.step_size  # (1, C, 3)
        return np.linalg.norm(task.positions[None, None] - moved[:, :, None], axis=3)

    model.predict = exact  # type: ignore[method-assign]
    action = skills.act(np.array([goal]), p.distances, p.lit, model, False, rng)[0]
    after = np.linalg.norm(task.positions[goal] - (p.wrist[0] + action * task.step_size))
    assert after < d[goal] - 0.03
