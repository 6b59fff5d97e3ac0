"""Graph families of generated worlds: deep graphs with bounded fan-in, schedules of several
changes, and a split no isomorphic pair crosses.

A *family* is ``(n, depth, fan_in)``: a world of ``n`` buttons (``layout.generate_layout``) and
graphs whose longest precondition chain is exactly ``depth`` (up to ``n - 1``) with at most
``fan_in`` preconditions a button (an AND of them, as always). Buttons sit on levels
``0..depth`` (every level used); a button above level 0 needs one button of the level just
below and, with probability ``extra``, each further button of a lower level, the extras cut
to ``fan_in`` in all.

**Split.** A task belongs to the development or the test split by a keyed hash of its first
graph's *structure* (:func:`structure_key`: a Weisfeiler-Lehman colour refinement, the same
for every relabelling of the buttons), and every later graph of its schedule is drawn from the
same split: isomorphic graphs always land in the same split, so no graph of one split is a
relabelled graph of the other.

**Schedule.** ``changes`` changes at even spacing over the run, alternating a new graph of the
family (the same depth) and a move (two buttons swap their caps' cells), starting with a graph.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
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
) -> Graph:
    """A random acyclic graph over ``names`` of exactly ``depth`` with at most ``fan_in``
    preconditions a button."""
    n = len(names)
    if fan_in < 1:
        raise ValueError(f"fan_in must be at least 1, not {fan_in}")
    level = random_levels(n, depth, rng)
    mapping: dict[str, list[str]] = {}
    for b in range(n):
        below = [p for p in range(n) if level[p] == level[b] - 1]
        lower = [p for p in range(n) if level[p] < level[b] - 1]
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
    """

    layout_seed: int
    buttons: dict[str, Position]
    graphs: tuple[tuple[int, Graph], ...]
    moves: tuple[tuple[int, dict[str, Position]], ...]


def _draw_in_split(
    names: Sequence[str], depth: int, fan_in: int, split: Split, rng: np.random.Generator
) -> Graph:
    for _ in range(MAX_CANDIDATES):
        graph = family_graph(names, depth, fan_in, rng)
        if family_split(graph) == split:
            return graph
    raise ValueError(f"no {split} graph of depth {depth} in {MAX_CANDIDATES} draws")


def _candidate(
    n: int, depth: int, fan_in: int, changes: int, epochs: int, index: int, split: Split
) -> FamilyTask | None:
    """Candidate ``index`` of the family: ``None`` when its first graph is the other split's."""
    rng = np.random.default_rng(np.random.SeedSequence([FAMILY_SEED, n, depth, fan_in, index]))
    layout_seed = int(rng.integers(2**31))
    buttons = generate_layout(n, layout_seed)
    names = list(buttons)
    first = family_graph(names, depth, fan_in, rng)
    if family_split(first) != split:
        return None
    graphs: list[tuple[int, Graph]] = [(0, first)]
    moves: list[tuple[int, dict[str, Position]]] = []
    current = dict(buttons)
    for i in range(changes):
        epoch = epochs * (i + 1) // (changes + 1)
        if i % 2 == 0:
            graphs.append((epoch, _draw_in_split(names, depth, fan_in, split, rng)))
        else:
            a, b = (names[j] for j in rng.choice(n, 2, replace=False))
            moved = {a: current[b], b: current[a]}
            current.update(moved)
            moves.append((epoch, moved))
    return FamilyTask(layout_seed, buttons, tuple(graphs), tuple(moves))


def family_tasks(
    split: Split,
    n: int,
    depth: int,
    count: int,
    fan_in: int = 3,
    changes: int = 0,
    epochs: int = 1,
) -> list[FamilyTask]:
    """The first ``count`` tasks of ``split`` in the family ``(n, depth, fan_in)``, no two of
    the same structure, each with ``changes`` changes over ``epochs`` epochs.

    The candidates of a family form one stream, each drawn from its own seed, so the k-th task
    of a split is the same whatever else is asked for.
    """
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r} (known: {', '.join(SPLITS)})")
    if changes and epochs <= changes:
        raise ValueError(f"{changes} changes need more than {changes} epochs (have {epochs})")
    found: list[FamilyTask] = []
    seen: set[str] = set()
    for index in range(MAX_CANDIDATES):
        if len(found) == count:
            break
        task = _candidate(n, depth, fan_in, changes, epochs, index, split)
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
