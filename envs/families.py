"""Graph families of generated worlds: deep graphs with bounded fan-in, schedules of several
changes, and a split no isomorphic pair crosses.

A *family* is ``(n, depth, fan_in)``: a world of ``n`` buttons (``layout.generate_layout``) and
graphs whose longest precondition chain is exactly ``depth`` (up to ``n - 1``) with at most
``fan_in`` preconditions a button (an AND of them, as always). Buttons sit on levels
``0..depth`` (every level used); a button above level 0 needs one button of the level just
below and, with probability ``extra``, each further button of a lower level, the extras cut
to ``fan_in`` in all.

**Decoys.** ``decoys`` of the ``n`` buttons (drawn once a task) are *decoys*: they light as any
button does, with preconditions of their own drawn as any button's (a level ``0..depth`` and a
precondition of the level just below, so they look like the real tasks), but no button's
preconditions ever name one, in any graph of the task's schedule. Lighting a decoy is never a
step towards another button: a distraction for a system that sequences its tasks. The levels
``0..depth`` are filled by the other ``n - decoys`` buttons, so the depth needs
``depth + decoys < n``. With no decoys a family draws exactly what it drew before they existed.

**Split.** A task belongs to the development or the test split by a keyed hash of its first
graph's *structure* (:func:`structure_key`: a Weisfeiler-Lehman colour refinement, the same
for every relabelling of the buttons), and every later graph of its schedule is drawn from the
same split: isomorphic graphs always land in the same split, so no graph of one split is a
relabelled graph of the other.

**Schedule.** ``changes`` changes at even spacing over the run, alternating a new graph of the
family (the same depth, the same decoys: a decoy stays a decoy) and a move (two buttons swap
their caps' cells, a decoy's as any other's), starting with a graph.
"""

from __future__ import annotations

import hashlib
from collections.abc import Collection, Sequence
from dataclasses import dataclass

import numpy as np

from .graphs import EXTRA_PRECONDITION, SPLITS, Split, random_levels
from .layout import generate_layout
from .task import Graph

#: the seed that defines the families' tasks and splits; changing it defines a new benchmark
FAMILY_SEED = 20261225
#: candidates drawn per family before giving up
MAX_CANDIDATES = 10_000
Position = tuple[float, float, float]


def family_graph(
    names: Sequence[str],
    depth: int,
    fan_in: int,
    rng: np.random.Generator,
    extra: float = EXTRA_PRECONDITION,
    decoys: Collection[int] = (),
) -> Graph:
    """A random acyclic graph over ``names`` of exactly ``depth`` with at most ``fan_in``
    preconditions a button, in which the buttons of index ``decoys`` are nobody's
    precondition (their levels drawn after the others', which use every level)."""
    n = len(names)
    if fan_in < 1:
        raise ValueError(f"fan_in must be at least 1, not {fan_in}")
    decoy = sorted(set(decoys))
    real = [b for b in range(n) if b not in decoy]
    level = np.empty(n, dtype=int)
    level[real] = random_levels(len(real), depth, rng)
    if decoy:  # no draw without decoys: the graphs drawn before decoys existed
        level[decoy] = rng.integers(0, depth + 1, len(decoy))
    mapping: dict[str, list[str]] = {}
    for b in range(n):
        below = [p for p in real if level[p] == level[b] - 1]
        lower = [p for p in real if level[p] < level[b] - 1]
        pres: list[int] = []
        if below:
            chain = int(rng.choice(below))
            extras = [p for p in [*below, *lower] if p != chain and rng.random() < extra]
            if len(extras) > fan_in - 1:
                extras = sorted(rng.choice(extras, fan_in - 1, replace=False).tolist())
            pres = [chain, *extras]
        mapping[names[b]] = [names[p] for p in sorted(pres)]
    return Graph.from_mapping(names, mapping)


def structure_key(graph: Graph) -> str:
    """The graph's structure up to a relabelling of its buttons: a Weisfeiler-Lehman hash
    (each button's colour refined by its preconditions' and its dependents' colours, ``n``
    rounds). Isomorphic graphs have the same key."""
    pre = graph.preconditions
    n = len(graph.names)
    colours = ["0"] * n
    for _ in range(n):
        colours = [
            hashlib.sha256(
                "|".join(
                    (
                        colours[b],
                        ",".join(sorted(colours[p] for p in np.flatnonzero(pre[b]))),
                        ",".join(sorted(colours[c] for c in np.flatnonzero(pre[:, b]))),
                    )
                ).encode()
            ).hexdigest()[:16]
            for b in range(n)
        ]
    return hashlib.sha256(",".join(sorted(colours)).encode()).hexdigest()[:16]


def family_split(graph: Graph, seed: int = FAMILY_SEED) -> Split:
    """The split of ``graph``'s structure under ``seed``: half the structures each."""
    digest = hashlib.sha256(f"{seed}:{structure_key(graph)}".encode()).digest()
    return SPLITS[digest[0] & 1]


@dataclass(frozen=True)
class FamilyTask:
    """One generated task: a world and its schedule.

    :param layout_seed: the world's ``layout.seed`` (``n`` buttons).
    :param buttons: the world's buttons (name -> cap centre), in observation order.
    :param graphs: ``[(from_epoch, graph), ...]``, the first from epoch 0.
    :param moves: ``[(from_epoch, {button: new cap centre}), ...]``.
    :param decoys: the buttons no graph of ``graphs`` makes a precondition, in observation
        order.
    """

    layout_seed: int
    buttons: dict[str, Position]
    graphs: tuple[tuple[int, Graph], ...]
    moves: tuple[tuple[int, dict[str, Position]], ...]
    decoys: tuple[str, ...] = ()


def _draw_in_split(
    names: Sequence[str],
    depth: int,
    fan_in: int,
    split: Split,
    rng: np.random.Generator,
    decoys: Collection[int],
) -> Graph:
    for _ in range(MAX_CANDIDATES):
        graph = family_graph(names, depth, fan_in, rng, decoys=decoys)
        if family_split(graph) == split:
            return graph
    raise ValueError(f"no {split} graph of depth {depth} in {MAX_CANDIDATES} draws")


def _candidate(
    n: int,
    depth: int,
    fan_in: int,
    changes: int,
    epochs: int,
    index: int,
    split: Split,
    decoys: int = 0,
) -> FamilyTask | None:
    """Candidate ``index`` of the family: ``None`` when its first graph is the other split's."""
    rng = np.random.default_rng(np.random.SeedSequence([FAMILY_SEED, n, depth, fan_in, index]))
    layout_seed = int(rng.integers(2**31))
    buttons = generate_layout(n, layout_seed)
    names = list(buttons)
    # Drawn only when there are decoys: without them the stream is the one it always was.
    decoy = sorted(rng.choice(n, decoys, replace=False).tolist()) if decoys else []
    first = family_graph(names, depth, fan_in, rng, decoys=decoy)
    if family_split(first) != split:
        return None
    graphs: list[tuple[int, Graph]] = [(0, first)]
    moves: list[tuple[int, dict[str, Position]]] = []
    current = dict(buttons)
    for i in range(changes):
        epoch = epochs * (i + 1) // (changes + 1)
        if i % 2 == 0:
            graphs.append((epoch, _draw_in_split(names, depth, fan_in, split, rng, decoy)))
        else:
            a, b = (names[j] for j in rng.choice(n, 2, replace=False))
            moved = {a: current[b], b: current[a]}
            current.update(moved)
            moves.append((epoch, moved))
    decoy_names = tuple(names[b] for b in decoy)
    return FamilyTask(layout_seed, buttons, tuple(graphs), tuple(moves), decoy_names)


def family_tasks(
    split: Split,
    n: int,
    depth: int,
    count: int,
    fan_in: int = 3,
    changes: int = 0,
    epochs: int = 1,
    decoys: int = 0,
) -> list[FamilyTask]:
    """The first ``count`` tasks of ``split`` in the family ``(n, depth, fan_in)``, no two of
    the same structure, each with ``changes`` changes over ``epochs`` epochs and ``decoys``
    decoy buttons.

    The candidates of a family form one stream, each drawn from its own seed, so the k-th task
    of a split is the same whatever else is asked for.
    """
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r} (known: {', '.join(SPLITS)})")
    if not 0 <= decoys < n - depth:
        needed = decoys + depth + 1
        raise ValueError(
            f"{decoys} decoys and depth {depth} need at least {needed} buttons (have {n})"
        )
    if changes and epochs <= changes:
        raise ValueError(f"{changes} changes need more than {changes} epochs (have {epochs})")
    found: list[FamilyTask] = []
    seen: set[str] = set()
    for index in range(MAX_CANDIDATES):
        if len(found) == count:
            break
        task = _candidate(n, depth, fan_in, changes, epochs, index, split, decoys)
        if task is None:
            continue
        key = structure_key(task.graphs[0][1])
        if key not in seen:
            seen.add(key)
            found.append(task)
    if len(found) < count:
        raise ValueError(
            f"only {len(found)} distinct {split} tasks of depth {depth} over {n} buttons "
            f"(fan-in {fan_in}) in {MAX_CANDIDATES} draws (asked for {count})"
        )
    return found
