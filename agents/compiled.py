"""The hot paths of the utility-model skills, world model and MLP, compiled by numba.

The same maths as ``agents/utility.py``, ``agents/world_model.py`` and ``agents/mlp.py`` (the
readable reference), operation by operation, with the random numbers drawn by the same calls
in the same order in Python; each function here replaces the method of the same name when
``agents/kernels.py`` selects the compiled path. Products are explicit loops in a fixed
order and ``fastmath`` is off, so that results do not depend on the CPU's BLAS kernels;
they differ from the NumPy path's by rounding (BLAS sums in its own order, with fused
multiply-adds; NumPy has its own ``exp`` and ``tanh``, and so do these kernels: a tanh
in plain arithmetic, :func:`_tanh`, that runs in SIMD lanes), not in what is computed.
``error_model="numpy"``: a float division by zero gives inf or NaN rather than raising,
which is what lets the loops run in SIMD lanes (it changes no value).

The compiled trial's hooks: ``harness/compiled_trial.py`` runs a utility-model system's
training trial and an evaluation's trials as one numba loop over the kinematic world, and
the agent's part of each step is this module's, through three public names: :func:`act_kernel`
(the action choice of ``UtilitySkills.act``), :func:`observe_kernel` (a training
transition's bookkeeping, ``UtilitySystem._observe_skill``) and :func:`act_arguments` (what
:func:`act_kernel` reads of the agent). What the loop hands back to the agent goes through
``UtilitySystem.observe_compiled_steps``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

from .. import kernels
from . import mlp
from .mlp import BETA1, BETA2, EPS, MLP

if TYPE_CHECKING:
    from .utility import UtilitySkills
    from .world_model import WorldModel

_NO_DRAWS = np.zeros(0)
#: all-False ``skip`` masks by batch size (nothing idle), never written
_NO_SKIP: dict[int, np.ndarray] = {}

#: ``1.5 * 2**52``: adding it rounds a float (of magnitude below 2**51) to a whole number,
#: which its low bits then hold (:func:`_pow2_of_rounded`)
ROUNDING_SHIFTER = 6755399441055744.0
LOG2E = 1.4426950408889634
#: ln 2 in two parts (Cody and Waite): ``k * LN2_HI`` is exact for the k used here
LN2_HI, LN2_LO = 6.93145751953125e-1, 1.42860682030941723212e-6
#: Cephes' exp on [-ln 2 / 2, ln 2 / 2]: ``exp(r) = (Q + r P) / (Q - r P)`` in ``r²``
EXP_P = (1.26177193074810590878e-4, 3.02994407707441961300e-2, 9.99999999999999999910e-1)
EXP_Q = (
    3.00198505138664455042e-6,
    2.52448340349684104192e-3,
    2.27265548208155028766e-1,
    2.00000000000000000009e0,
)
#: Cephes' tanh below 0.625: ``x + x s P(s) / Q(s)``, ``s = x²``, Q monic
TANH_P = (-9.64399179425052238628e-1, -9.92877231001918586564e1, -1.61468768441708447952e3)
TANH_Q = (1.12811678491632931402e2, 2.23548839060100448583e3, 4.84406305325125486048e3)


@intrinsic
def _pow2_of_rounded(typingctx, shifted):  # type: ignore[no-untyped-def]
    """``2**k`` for the whole ``k`` that ``shifted = k + ROUNDING_SHIFTER`` holds in its low
    bits, by building the float's bits (integer adds and a shift, which run in SIMD lanes;
    a float-to-integer conversion of four doubles does not exist in AVX2)."""
    signature = types.float64(types.float64)

    def codegen(context, builder, sig, args):  # type: ignore[no-untyped-def]
        i64 = ir.IntType(64)
        k = builder.sub(builder.bitcast(args[0], i64), ir.Constant(i64, 0x4338000000000000))
        exponent = builder.shl(builder.add(k, ir.Constant(i64, 1023)), ir.Constant(i64, 52))
        return builder.bitcast(exponent, ir.DoubleType())

    return signature, codegen


@njit(inline="always", error_model="numpy")
def _tanh(x):  # type: ignore[no-untyped-def]
    """tanh in plain arithmetic, so that a loop of it runs in SIMD lanes (libm's tanh is a
    call per element): within 3 ulp of NumPy's tanh, as libm's is (tests/test_kernels.py).
    Cephes' tanh: below 0.625 a rational function of ``x²``; above, ``(1 - e) / (1 + e)``
    with ``e = exp(-2|x|)`` from Cephes' exp, the two fractions merged into one, and both
    branches' fractions selected before a single division."""
    a = abs(x)
    s = x * x
    small_top = x * s * ((TANH_P[0] * s + TANH_P[1]) * s + TANH_P[2])
    small_bottom = ((s + TANH_Q[0]) * s + TANH_Q[1]) * s + TANH_Q[2]
    y = -2.0 * (a if a < 20.0 else 20.0)  # tanh(20) is 1 in float64
    shifted = y * LOG2E + ROUNDING_SHIFTER
    k = shifted - ROUNDING_SHIFTER  # y / ln 2, rounded to a whole number
    r = (y - k * LN2_HI) - k * LN2_LO
    rr = r * r
    rp = r * ((EXP_P[0] * rr + EXP_P[1]) * rr + EXP_P[2])
    q = ((EXP_Q[0] * rr + EXP_Q[1]) * rr + EXP_Q[2]) * rr + EXP_Q[3]
    below, above = q - rp, _pow2_of_rounded(shifted) * (q + rp)  # e = above / below
    big_top = below - above
    small = a < 0.625
    top = small_top if small else (big_top if x > 0.0 else -big_top)
    bottom = small_bottom if small else below + above
    out = (x if small else 0.0) + top / bottom
    return out if x == x and x != 0.0 else x  # NaN stays NaN, -0 stays -0


@njit(cache=True, error_model="numpy")
def tanh_array(x):  # type: ignore[no-untyped-def]
    """:func:`_tanh` of every element of a 1-D array (for the tests)."""
    out = np.empty_like(x)
    for i in range(len(x)):
        out[i] = _tanh(x[i])
    return out


@njit(cache=True, error_model="numpy")
def _shared_layer(x, divisor, w1, offset, bias):  # type: ignore[no-untyped-def]
    """``(x / divisor) @ w1[offset:offset+len(x)] + bias``: the part of a first layer that a
    world's candidates share (the world model's distances, or the lit vector of a skill
    with context)."""
    out = np.zeros(w1.shape[1])
    for k in range(len(x)):
        xk = x[k] / divisor
        for j in range(len(out)):
            out[j] += xk * w1[offset + k, j]
    for j in range(len(out)):
        out[j] += bias[j]
    return out


@njit(cache=True, error_model="numpy")
def _predict_candidates(distances, moves, shared, w1, w2, b2, step_size, h, out):  # type: ignore[no-untyped-def]
    """``WorldModel.predict`` of a world's candidates ``moves`` (3, C), into ``out`` (n, C);
    ``h``: (H, C) scratch. Candidates are the innermost axis, so that every loop over them
    runs in SIMD lanes while each sum keeps its terms in order."""
    n, count = len(distances), moves.shape[1]
    for j in range(h.shape[0]):
        row = h[j]
        row[:] = 0.0
        for k in range(3):
            weight, move = w1[n + k, j], moves[k]
            for c in range(count):
                row[c] += move[c] * weight
        for c in range(count):
            row[c] = _tanh(shared[j] + row[c])
    for i in range(n):
        predicted = out[i]
        predicted[:] = 0.0
        for j in range(h.shape[0]):
            weight, hidden = w2[j, i], h[j]
            for c in range(count):
                predicted[c] += hidden[c] * weight
        for c in range(count):
            predicted[c] = distances[i] + step_size * (predicted[c] + b2[i])


@njit(cache=True, error_model="numpy")
def _logits(x, w1, bias, w2, b2, inverse_scale, scale_first, pre, out):  # type: ignore[no-untyped-def]
    """The pre-sigmoid utilities ``out`` (C,) of the predicted perceptions ``x`` (n, C)
    (``UtilitySkills._logits``: a single world scales the inputs before the product, a batch
    scales the product); ``pre``: (H, C) scratch."""
    count = x.shape[1]
    for j in range(pre.shape[0]):
        row = pre[j]
        row[:] = 0.0
        for k in range(x.shape[0]):
            weight, inputs = w1[k, j], x[k]
            for c in range(count):
                xk = inputs[c] * inverse_scale if scale_first else inputs[c]
                row[c] += xk * weight
        for c in range(count):
            z = row[c] if scale_first else row[c] * inverse_scale
            row[c] = _tanh(z + bias[j])
    out[:] = 0.0
    for j in range(pre.shape[0]):
        weight, hidden = w2[j, 0], pre[j]
        for c in range(count):
            out[c] += hidden[c] * weight
    for c in range(count):
        out[c] += b2[0]


@njit(cache=True, error_model="numpy")
def act_kernel(  # type: ignore[no-untyped-def]
    distances, cands, lit, goals, traces, wm, skill, uniforms, skip, predicted, actions, chosen
):
    """``WorldModel.predict``, ``UtilitySkills._logits`` and the choice of
    ``UtilitySkills.act``: the predicted distances ``(B, C, n)``, the chosen actions
    ``(B, 3)``, the candidate each world takes (softmax on ``uniforms``, one per world, or
    argmax without them), written into the last three arguments, and returns how many
    worlds fall back: those whose skill has no trace yet (``traces[goal] == 0``) get -1 and
    their action is left to fill. Worlds where ``skip`` holds are not computed (action 0,
    candidate 0, or -1 when they would fall back). Every sum runs over its terms in the
    order the NumPy path writes them (the innermost loops run across candidates, not
    terms). The outputs are the caller's arrays because returning arrays from a kernel
    costs more than allocating them."""
    w1, b1, w2, b2, distance_scale, step_size = wm
    u1, c1, u2, c2, inverse_scale, context, temperature = skill
    batch, count, _ = cands.shape
    n = distances.shape[1]
    moves, x = np.empty((3, count)), np.empty((n, count))
    h, pre = np.empty((w1.shape[2], count)), np.empty((u1.shape[2], count))
    logits = np.empty(count)
    fallbacks = 0
    for b in range(batch):
        if skip[b]:
            chosen[b] = -1 if traces[goals[b]] == 0 else 0
            fallbacks += traces[goals[b]] == 0
            continue
        shared = _shared_layer(distances[b], distance_scale, w1[0], 0, b1[0])
        g = goals[b]
        on = np.where(lit[b], 1.0, 0.0)
        bias = _shared_layer(on, 1.0, u1[g], n, c1[g]) if context else c1[g]
        moves[:] = cands[b].T
        _predict_candidates(distances[b], moves, shared, w1[0], w2[0], b2[0], step_size, h, x)
        predicted[b] = x.T
        _logits(x, u1[g], bias, u2[g], c2[g], inverse_scale, batch == 1, pre, logits)
        if traces[g] == 0:
            chosen[b] = -1
            fallbacks += 1
            continue
        if len(uniforms) == 0:
            chosen[b] = np.argmax(logits)
        else:
            chosen[b] = _softmax_choice(logits, uniforms[b], temperature)
        actions[b] = cands[b, chosen[b]]
    return fallbacks


@njit(cache=True, error_model="numpy")
def _softmax_choice(logits, uniform, temperature):  # type: ignore[no-untyped-def]
    count = len(logits)
    values = 1.0 / (1.0 + np.exp(-logits))
    top = values.max()
    cdf = np.empty(count)
    total = 0.0
    for c in range(count):
        total += np.exp((values[c] - top) / temperature)
        cdf[c] = total
    threshold = uniform * cdf[count - 1]
    below = 0
    for c in range(count):
        below += cdf[c] < threshold
    return below


def act_arguments(
    skills: UtilitySkills, world_model: WorldModel
) -> tuple[tuple[object, ...], tuple[object, ...], np.ndarray]:
    """What :func:`act_kernel` reads of a utility-model system, as its ``wm``, ``skill`` and
    ``traces`` arguments: the world model's network, distance scale and step size; the
    skills' networks, inverse distance scale, context flag and temperature; the skills'
    trace counts (the arrays are the agent's own, not copies)."""
    p = skills.params
    wm = (*world_model.net.params, world_model.params.distance_scale, world_model.step_size)
    skill = (*skills.nets.params, 1.0 / p.distance_scale, skills.context, p.temperature)
    return wm, skill, skills.pos_size


def act(
    skills: UtilitySkills,
    goals: np.ndarray,
    distances: np.ndarray,
    lit: np.ndarray,
    world_model: WorldModel,
    explore: bool,
    rng: np.random.Generator,
    idle: np.ndarray | None = None,
) -> np.ndarray:
    """``UtilitySkills.act``, compiled (the same draws: candidates, then the softmax's
    uniforms, then the fallbacks'). ``idle`` worlds (their actions discarded by the caller)
    are skipped where their draws do not depend on what they compute: always, but for a
    fallback when exploring (novelty reads the predictions); their actions are 0."""
    p = skills.params
    batch = len(goals)
    cands = rng.uniform(-1.0, 1.0, size=(batch, p.candidates, 3))
    uniforms = rng.random(batch) if explore and p.selection == "softmax" else _NO_DRAWS
    wm, skill, traces = act_arguments(skills, world_model)
    predicted = np.empty((batch, p.candidates, skills.n))
    actions, chosen = np.zeros((batch, 3)), np.empty(batch, dtype=np.int64)
    if idle is None:
        if (skip := _NO_SKIP.get(batch)) is None:
            skip = _NO_SKIP[batch] = np.zeros(batch, dtype=bool)
    else:
        skip = idle & (traces[goals] > 0) if explore else idle
    outputs = (predicted, actions, chosen)
    fallbacks = act_kernel(
        distances, cands, lit, goals, traces, wm, skill, uniforms, skip, *outputs
    )
    if fallbacks:
        for b in np.flatnonzero(chosen < 0):
            if skip[b]:  # not exploring: a fallback is one uniform draw, whatever it computed
                rng.integers(p.candidates)
                continue
            actions[b] = cands[b, skills._fallback(int(goals[b]), predicted[b], explore, rng)]
    return actions


@njit(cache=True, error_model="numpy")
def _gather(x_a, y_a, rows_a, x_b, rows_b):  # type: ignore[no-untyped-def]
    """The batch: rows ``rows_a`` of ``(x_a, y_a)``, then rows ``rows_b`` of ``x_b`` with
    target 0 (anti-traces); the inputs ``(B, in)`` and transposed ``(in, B)``."""
    size_a = len(rows_a)
    x = np.empty((size_a + len(rows_b), x_a.shape[1]))
    y = np.zeros((len(x), y_a.shape[1]))
    for r in range(size_a):
        x[r] = x_a[rows_a[r]]
        y[r] = y_a[rows_a[r]]
    for r in range(len(rows_b)):
        x[size_a + r] = x_b[rows_b[r]]
    return x, x.T.copy(), y


@njit(cache=True, error_model="numpy")
def _forward(x_t, w1, b1, w2, b2, sigmoid):  # type: ignore[no-untyped-def]
    """Hidden activations ``(H, B)`` and outputs ``(out, B)`` of one network for the inputs
    ``(in, B)``: the batch is the innermost axis, so that every loop runs in SIMD lanes
    while each sum adds its terms in the order of the formula (input by input, unit by
    unit)."""
    batch = x_t.shape[1]
    h_t = _products_t(x_t, w1)
    for j in range(len(h_t)):
        for r in range(batch):
            h_t[j, r] = _tanh(h_t[j, r] + b1[j])
    out_t = _products_t(h_t, w2)
    for o in range(len(out_t)):
        for r in range(batch):
            z = out_t[o, r] + b2[o]
            out_t[o, r] = 1.0 / (1.0 + np.exp(-z)) if sigmoid else z
    return h_t, out_t


@njit(cache=True, error_model="numpy")
def _products_t(inputs_t, weights):  # type: ignore[no-untyped-def]
    """``(inputs @ weights).T`` for transposed inputs ``(in, B)``: ``(out, B)``, each sum
    over the inputs in order, the batch innermost (in SIMD lanes)."""
    out_t = np.zeros((weights.shape[1], inputs_t.shape[1]))
    for o in range(len(out_t)):
        row = out_t[o]
        for j in range(len(inputs_t)):
            weight, inputs = weights[j, o], inputs_t[j]
            for r in range(len(row)):
                row[r] += inputs[r] * weight
    return out_t


@njit(cache=True, error_model="numpy")
def _gradients(x, y, h_t, out_t, w2, sigmoid):  # type: ignore[no-untyped-def]
    """The mean squared error and its gradients with respect to ``(w1, b1, w2, b2)``, from
    :func:`_forward`'s transposed activations. Each sum over the batch adds its rows in
    order (the batch is the outer loop there, the units innermost)."""
    n_out, batch = out_t.shape
    loss, grad, grad_t = _output_gradients(y, out_t, sigmoid)
    grad_h_t = _products_t(grad_t, w2.T)
    for j in range(len(h_t)):
        for r in range(batch):
            grad_h_t[j, r] *= 1.0 - h_t[j, r] * h_t[j, r]
    grad_h, h = grad_h_t.T.copy(), h_t.T.copy()
    g_w1, g_b1 = np.zeros((x.shape[1], len(h_t))), np.zeros(len(h_t))
    g_w2_t, g_b2 = np.zeros((n_out, len(h_t))), np.zeros(n_out)
    for r in range(batch):
        for k in range(x.shape[1]):
            xk = x[r, k]
            for j in range(len(h_t)):
                g_w1[k, j] += xk * grad_h[r, j]
        for j in range(len(h_t)):
            g_b1[j] += grad_h[r, j]
        for o in range(n_out):
            g = grad[r, o]
            for j in range(len(h_t)):
                g_w2_t[o, j] += h[r, j] * g
            g_b2[o] += g
    return loss, (g_w1, g_b1, g_w2_t.T.copy(), g_b2)


@njit(cache=True, error_model="numpy")
def _output_gradients(y, out_t, sigmoid):  # type: ignore[no-untyped-def]
    """The mean squared error of the outputs ``(out, B)`` against ``y`` ``(B, out)`` (its
    terms added row by row) and its gradient with respect to the pre-activations, both
    ways round."""
    n_out, batch = out_t.shape
    count = n_out * batch
    grad, grad_t = np.empty((batch, n_out)), np.empty((n_out, batch))
    total = 0.0
    for r in range(batch):
        for o in range(n_out):
            out = out_t[o, r]
            err = out - y[r, o]
            total += err * err
            g = 2.0 * err / count
            g = g * out * (1.0 - out) if sigmoid else g
            grad[r, o] = g
            grad_t[o, r] = g
    return total / count, grad, grad_t


@njit(cache=True, error_model="numpy")
def _adam(param, m, v, grad, step):  # type: ignore[no-untyped-def]
    """``MLP.fit_batch``'s Adam update of one parameter array, in place."""
    param, m, v, grad = param.reshape(-1), m.reshape(-1), v.reshape(-1), grad.reshape(-1)
    for i in range(len(param)):
        m[i] = m[i] * BETA1 + (1.0 - BETA1) * grad[i]
        v[i] = v[i] * BETA2 + (1.0 - BETA2) * grad[i] * grad[i]
        param[i] -= step * m[i] / (np.sqrt(v[i]) + EPS)


@njit(cache=True, error_model="numpy")
def _fit(x_a, y_a, rows_a, x_b, rows_b, params, m, v, member, step, sigmoid):  # type: ignore[no-untyped-def]
    """``MLP.fit_batch`` (no sample weights) of network ``member`` on :func:`_gather`'s
    batch; ``params``, ``m``, ``v``: the MLP's ``(w1, b1, w2, b2)`` and Adam moments;
    ``step``: Adam's bias-corrected step size. Returns the loss."""
    w1, b1, w2, b2 = params[0][member], params[1][member], params[2][member], params[3][member]
    x, x_t, y = _gather(x_a, y_a, rows_a, x_b, rows_b)
    h_t, out_t = _forward(x_t, w1, b1, w2, b2, sigmoid)
    loss, grads = _gradients(x, y, h_t, out_t, w2, sigmoid)
    _adam(w1, m[0][member], v[0][member], grads[0], step)
    _adam(b1, m[1][member], v[1][member], grads[1], step)
    _adam(w2, m[2][member], v[2][member], grads[2], step)
    _adam(b2, m[3][member], v[3][member], grads[3], step)
    return loss


@njit(cache=True, error_model="numpy")
def _train(  # type: ignore[no-untyped-def]
    rng, x_a, y_a, size_a, count_a, x_b, size_b, count_b, params, m, v, member, steps, sigmoid
):
    """``len(steps)`` Adam steps of network ``member`` (:func:`_fit`, ``steps``: each one's
    step size), each on ``count_a`` rows drawn from the first ``size_a`` of ``(x_a, y_a)``,
    then ``count_b`` from the first ``size_b`` of ``x_b`` (target 0). The rows are drawn
    by ``rng`` here, in the order the NumPy path draws them: numba's ``Generator.integers``
    is NumPy's algorithm on the same bit generator, so the stream is the same. Returns the
    last step's loss."""
    loss = np.nan
    no_rows = np.zeros(0, dtype=np.int64)
    for s in range(len(steps)):
        rows_a = rng.integers(0, size_a, count_a)
        rows_b = rng.integers(0, size_b, count_b) if count_b else no_rows
        loss = _fit(x_a, y_a, rows_a, x_b, rows_b, params, m, v, member, steps[s], sigmoid)
    return loss


def _train_rows(
    net: MLP,
    member: int,
    steps: int,
    rng: np.random.Generator,
    a: tuple[np.ndarray, np.ndarray, int, int],
    b: tuple[np.ndarray, int, int],
) -> float:
    """``steps`` gradient steps of ``net``'s ``member`` in one call (:func:`_train`):
    ``a = (x, y, size, count)``, ``b = (x, size, count)``. Adam's step sizes are counted
    here first, as ``MLP.fit_batch`` would count them step by step."""
    step_sizes = net.adam_steps(member, steps)
    sigmoid = net.output == "sigmoid"
    moments = (tuple(net._m), tuple(net._v))
    state = (tuple(net.params), *moments, member, step_sizes, sigmoid)
    return float(_train(rng, *a, *b, *state))


@njit(cache=True, error_model="numpy")
def _store_transition(inputs, targets, row, distances, action, next_distances, scale, step):  # type: ignore[no-untyped-def]
    n = len(distances)
    for i in range(n):
        inputs[row, i] = distances[i] / scale
        targets[row, i] = (next_distances[i] - distances[i]) / step
    for k in range(len(action)):
        inputs[row, n + k] = action[k]


def add_transition(
    model: WorldModel, distances: np.ndarray, action: np.ndarray, next_distances: np.ndarray
) -> None:
    """``WorldModel.add``, compiled (element by element, so bit for bit the same)."""
    buffer = model.params.buffer
    row = model.writes % buffer
    scale, step = model.params.distance_scale, model.step_size
    _store_transition(
        model.inputs, model.targets, row, distances, action, next_distances, scale, step
    )
    model.writes += 1
    model.size = min(model.size + 1, buffer)


@njit(cache=True, error_model="numpy")
def observe_kernel(
    inputs,
    targets,
    row,
    distances,
    action,
    next_distances,
    scale,
    step,
    memory,
    goal,
    inverse_scale,
    lit,
    context,
    features,
):  # type: ignore[no-untyped-def]
    """:func:`_store_transition`, then ``UtilitySkills.remember`` of ``next_distances`` in
    skill ``goal``'s novelty memory ``memory = (seen, writes, sizes)``, and its
    ``UtilitySkills.features`` (into ``features``); elementwise, so the same bits."""
    _store_transition(inputs, targets, row, distances, action, next_distances, scale, step)
    seen, writes, sizes = memory
    n, capacity = len(next_distances), seen.shape[1]
    slot = writes[goal] % capacity
    for i in range(n):
        seen[goal, slot, i] = next_distances[i]
        features[i] = next_distances[i] * inverse_scale
        if context:
            features[n + i] = 1.0 if lit[i] else 0.0
    writes[goal] += 1
    sizes[goal] = min(sizes[goal] + 1, capacity)


def observe(
    model: WorldModel,
    skills: UtilitySkills,
    goal: int,
    distances: np.ndarray,
    action: np.ndarray,
    next_distances: np.ndarray,
    lit: np.ndarray,
) -> np.ndarray:
    """``WorldModel.add``, ``UtilitySkills.remember`` and ``UtilitySkills.features`` of one
    training transition of skill ``goal`` (``UtilitySystem._observe_skill``) in one call:
    returns the skill's inputs for the next distances in the context ``lit``."""
    buffer = model.params.buffer
    features = np.empty(2 * skills.n if skills.context else skills.n)
    observe_kernel(
        model.inputs,
        model.targets,
        model.writes % buffer,
        distances,
        action,
        next_distances,
        model.params.distance_scale,
        model.step_size,
        (skills.seen, skills.seen_writes, skills.seen_size),
        goal,
        1.0 / skills.params.distance_scale,
        lit,
        skills.context,
        features,
    )
    model.writes += 1
    model.size = min(model.size + 1, buffer)
    return features


def train_skill(skills: UtilitySkills, goal: int, rng: np.random.Generator) -> None:
    """``UtilitySkills.train``, compiled."""
    pos, neg = int(skills.pos_size[goal]), int(skills.neg_size[goal])
    p = skills.params
    if pos == 0 or p.train_steps == 0:
        return
    half = p.batch // 2 if neg else p.batch
    targets = skills.pos_y[goal].reshape(-1, 1)  # a contiguous view, as every array here
    traces = (skills.pos_x[goal], targets, pos, half)
    anti_traces = (skills.neg_x[goal], neg, p.batch - half if neg else 0)
    skills.loss[goal] = _train_rows(skills.nets, goal, p.train_steps, rng, traces, anti_traces)


def train_world_model(model: WorldModel, rng: np.random.Generator) -> None:
    """``WorldModel.train``, compiled."""
    p = model.params
    if model.size < p.batch or p.train_steps == 0:
        return
    replay = (model.inputs, model.targets, model.size, p.batch)
    model.loss = _train_rows(model.net, 0, p.train_steps, rng, replay, (model.inputs, 0, 0))


kernels.refresh_cache(  # the MLP's constants are compiled in
    [kernel for kernel in list(globals().values()) if hasattr(kernel, "_cache")],
    (__file__, mlp.__file__),
)
