"""Random acyclic dependency graphs from a seeded generator, stratified by depth, in two
fixed splits.

The *depth* of a button is the length of its longest chain of preconditions (a button with
none has depth 0; in the paper's G1, cyan <- blue <- green <- red has depth 3); a graph's depth
is its buttons' largest. The generator builds a graph of an exact depth d by putting the
buttons on levels 0..d (every level used), giving each button above level 0 one precondition
on the level just below (so its depth is its level) and, with probability ``extra``, each
further button of any lower level as a precondition too (fan-in).

**Splits.** Every graph belongs to exactly one split, decided by a keyed hash of the graph
itself (:func:`split_of`) under :data:`GENERATOR_SEED`: the *development* split is for tuning
systems and choosing defaults; the *test* split is only for reporting. The two are disjoint
by construction, and a graph drawn twice always lands in the same split. Both splits come
from one candidate stream per depth, so the k-th development graph of a depth is the same
whatever else is asked for.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Sequence
from typing import Literal

import numpy as np

from .task import DEFAULT_BUTTONS, Graph

#: the seed that defines both splits; changing it defines a new benchmark
GENERATOR_SEED = 20250610
#: probability of each extra (non-chain) precondition from a lower level
EXTRA_PRECONDITION = 0.25
Split = Literal["development", "test"]
SPLITS: tuple[Split, ...] = ("development", "test")
# Candidates drawn per depth before giving up (a depth with few graphs, e.g. with few
# buttons, runs out; the error names it rather than looping for ever).
MAX_CANDIDATES = 10_000


def depths(graph: Graph) -> list[int]:
    """Each button's depth: the length of its longest precondition chain."""
    depth = [0] * len(graph.names)
    for b in graph.order():  # preconditions come first, so theirs are final
        pres = np.flatnonzero(graph.preconditions[b])
        depth[b] = 1 + max(depth[p] for p in pres) if len(pres) else 0
    return depth


def graph_depth(graph: Graph) -> int:
    """The graph's depth: its longest precondition chain."""
    return max(depths(graph), default=0)


def canonical(graph: Graph) -> str:
    """The graph as a canonical string (sorted names and preconditions): its identity."""
    mapping = {name: sorted(pres) for name, pres in graph.to_mapping().items()}
    return json.dumps(mapping, sort_keys=True, separators=(",", ":"))


def split_of(graph: Graph, seed: int = GENERATOR_SEED) -> Split:
    """The split ``graph`` belongs to under ``seed``: a keyed hash, half the graphs each."""
    digest = hashlib.sha256(f"{seed}:{canonical(graph)}".encode()).digest()
    return SPLITS[digest[0] & 1]


def random_levels(n: int, depth: int, rng: np.random.Generator) -> np.ndarray:
    """``(n,)`` levels ``0..depth`` of ``n`` buttons, every level used: one button each, the
    rest on random levels (a button's depth is its level once it needs one of the level
    below).

    :raises ValueError: fewer than ``depth + 1`` buttons.
    """
    if not 0 <= depth < n:
        raise ValueError(f"depth {depth} needs at least {depth + 1} buttons (have {n})")
    order = rng.permutation(n)
    level = np.empty(n, dtype=int)
    level[order[: depth + 1]] = np.arange(depth + 1)
    level[order[depth + 1 :]] = rng.integers(0, depth + 1, n - depth - 1)
    return level


def random_graph(
    names: Sequence[str], depth: int, rng: np.random.Generator, extra: float = EXTRA_PRECONDITION
) -> Graph:
    """A random acyclic graph over ``names`` whose depth is exactly ``depth``.

    :param names: the buttons (at least ``depth + 1`` of them).
    :param depth: the longest precondition chain wanted.
    :param rng: the source of randomness.
    :param extra: probability of each extra precondition from a lower level.
    """
    n = len(names)
    level = random_levels(n, depth, rng)
    mapping: dict[str, list[str]] = {}
    for b in range(n):
        below = [p for p in range(n) if level[p] == level[b] - 1]
        lower = [p for p in range(n) if level[p] < level[b] - 1]
        pres: set[int] = set()
        if below:
            pres.add(int(rng.choice(below)))
            pres |= {p for p in below if p not in pres and rng.random() < extra}
        pres |= {p for p in lower if rng.random() < extra}
        mapping[names[b]] = [names[p] for p in sorted(pres)]
    return Graph.from_mapping(names, mapping)


def split_graphs(
    split: Split,
    depth: int,
    count: int,
    names: Sequence[str] = DEFAULT_BUTTONS,
    seed: int = GENERATOR_SEED,
) -> list[Graph]:
    """The first ``count`` distinct graphs of ``split`` with exactly ``depth``.

    :param split: ``development`` (tuning) or ``test`` (reporting only).
    :param depth: the depth stratum.
    :param count: how many graphs.
    :param names: the buttons.
    :param seed: the generator's seed (it defines the splits).
    """
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r} (known: {', '.join(SPLITS)})")
    # One stream per (seed, buttons, depth): asking for more graphs only appends to the list.
    names_key = int.from_bytes(hashlib.sha256(",".join(names).encode()).digest()[:4], "big")
    rng = np.random.default_rng(np.random.SeedSequence([seed, names_key, depth]))
    found: list[Graph] = []
    seen: set[str] = set()
    for _ in range(MAX_CANDIDATES):
        if len(found) == count:
            return found
        graph = random_graph(names, depth, rng)
        key = canonical(graph)
        if key not in seen and split_of(graph, seed) == split:
            found.append(graph)
        seen.add(key)
    if len(found) == count:
        return found
    raise ValueError(
        f"only {len(found)} distinct {split} graphs of depth {depth} over {len(names)} buttons "
        f"in {MAX_CANDIDATES} draws (asked for {count})"
    )
