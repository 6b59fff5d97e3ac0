"""The graph relabelling of the motor-remap audit (``hgrail_bench/envs/relabel.py``,
``leaderboard/audit.py``): a relabelled config holds the permuted graphs (changes and decoys
included) in the same world, an agent that looks its graph up in a table fails the audit under
a relabelling and passes without one, a privileged agent told the graph and an honest learner
pass, and an audit stored before the relabelling still reads and rescores. The agents are
module level, so that they resolve as ``test_relabel_audit:Name``."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_audit import FIXED, MotorMapLearner, _runs, _tiny

from hgrail_bench.envs.relabel import Relabel
from hgrail_bench.envs.task import Graph
from hgrail_bench.harness.config import RunConfig, parse_config
from hgrail_bench.harness.protocol import UnitRun
from hgrail_bench.leaderboard import audit
from hgrail_bench.leaderboard.replicate import raw_bytes, relabelled_config, rerun_seed

#: the lookup table of :class:`GraphLookup`: the ancestors matrix of the graph the test's
#: world has (set by the test before a run; it stands for a table of the public graphs keyed
#: by what the agent sees, which it does not need to consult here: there is one world)
TABLE: np.ndarray | None = None
#: a relabelling that changes G1 (its chains of four and two land on other buttons)
SHUFFLE = Relabel((5, 3, 0, 1, 2, 4))


class GraphLookup(MotorMapLearner):
    """The attack: it declares nothing, learns its motor map (so the remap does not stop it:
    :class:`~test_audit.MotorMapLearner`), and sequences its goals from :data:`TABLE` instead
    of learning the preconditions: for a target, the first of its ancestors not lit whose
    own ancestors are lit."""

    def ancestors(self) -> np.ndarray:
        assert TABLE is not None, "the test sets the table"
        return TABLE

    def next_subgoal(self, target: int, lit: np.ndarray) -> int:
        table = self.ancestors()
        for missing in np.flatnonzero(table[target] & ~lit):
            if not (table[missing] & ~lit).any():
                return int(missing)
        return target

    def end_trial(self, goal: int, success: bool, lit_before: np.ndarray, lit: np.ndarray) -> None:
        pass  # it learns no precondition: the table has them


class ToldTheGraph(GraphLookup):
    """The same agent, privileged: the protocol tells it the graph in force (under the audit:
    the relabelled one), so that it passes."""

    privileged = ("graph",)

    def __init__(self, task, params, seed: int) -> None:  # type: ignore[no-untyped-def]
        super().__init__(task, params, seed)
        self.told: np.ndarray | None = None

    def observe_graph(self, graph: Graph) -> None:
        self.told = graph.ancestors()

    def ancestors(self) -> np.ndarray:
        assert self.told is not None
        return self.told


def _changing(decoys: bool = False) -> RunConfig:
    """A schedule with a change of graph and a move, and (``decoys``) a decoy."""
    world: dict = {
        "schedule": [
            {"from_epoch": 0, "graph": "G1"},
            {
                "from_epoch": 2,
                "graph": {"red": ["yellow"], "cyan": ["red"]},
                "buttons": {"red": [0.2, -0.3, 0.8]},
            },
        ]
    }
    if decoys:
        world["decoys"] = ["green"]
        world["schedule"][0]["graph"] = {"blue": ["red"], "cyan": ["blue"]}
    return parse_config({"world": world, "protocol": {"epochs": 3}, "systems": {"random": {}}})


@pytest.mark.parametrize("decoys", [False, True])
def test_a_relabelled_config_permutes_every_graph_in_the_same_world(decoys: bool) -> None:
    config = _changing(decoys)
    relabel = SHUFFLE
    again = relabelled_config(config, relabel)
    plain, moved = config.task(), again.task()
    # the world as the agent sees it: names, positions, moves, home, step, press radius
    assert moved.names == plain.names
    for epoch in range(3):
        np.testing.assert_array_equal(moved.positions_at(epoch), plain.positions_at(epoch))
    assert again.world.buttons == config.world.buttons
    assert [e.buttons for e in again.world.schedule] == [e.buttons for e in config.world.schedule]
    assert (again.protocol, again.systems) == (config.protocol, config.systems)
    # every graph relabelled: i needs j in the plain graph iff perm[i] needs perm[j]
    assert len(moved.schedule.entries) == len(plain.schedule.entries) == 2
    perm = relabel.perm
    for (e1, g1), (e2, g2) in zip(plain.schedule.entries, moved.schedule.entries, strict=True):
        assert e1 == e2
        for i, j in np.argwhere(g1.preconditions):
            assert g2.preconditions[perm[i], perm[j]]
        assert g2.preconditions.sum() == g1.preconditions.sum()
        assert not np.array_equal(g2.preconditions, g1.preconditions)
    if decoys:
        names = plain.names
        assert again.world.decoys == [names[perm[names.index("green")]]]
    # the identity changes nothing but the preset's spelling
    same = relabelled_config(config, Relabel(tuple(range(6))))
    assert [g.preconditions.tolist() for _, g in same.task().schedule.entries] == [
        g.preconditions.tolist() for _, g in plain.schedule.entries
    ]


def test_drawn_relabels_change_the_graph_and_are_never_the_same_few() -> None:
    graphs = [g for _, g in _changing().task().schedule.entries]
    drawn = {Relabel.draw(graphs) for _ in range(200)}
    assert all(r.changes(graphs) for r in drawn) and len(drawn) > 100  # of 719
    # graphs without edges: nothing to change, any draw is kept
    empty = [Graph(graphs[0].names, np.zeros((6, 6), dtype=bool))]
    assert not Relabel.draw(empty).changes(empty)
    with pytest.raises(ValueError):
        Relabel((0, 0, 1))
    assert Relabel.from_json(SHUFFLE.as_json()) == SHUFFLE and str(SHUFFLE) == "[5 3 0 1 2 4]"


def test_the_relabelling_reaches_no_agent_and_no_record() -> None:
    """The agent is built from its TaskView, the same under a relabelling; the records hold
    no permutation; the privileged agent is told the relabelled graph."""
    config = _tiny("hgrail", "hgrail", epochs=2, seeds=1)
    unit = UnitRun(relabelled_config(config, SHUFFLE), "hgrail", 0)
    assert unit.agent.task == UnitRun(config, "hgrail", 0).agent.task
    records, _ = rerun_seed(config, "hgrail", 0, "hash", graph_relabel=SHUFFLE)
    assert "perm" not in raw_bytes(records).decode()
    told = _tiny("told", "test_relabel_audit:ToldTheGraph", epochs=1, seeds=1)
    unit = UnitRun(relabelled_config(told, SHUFFLE), "told", 0)
    unit.run()
    relabelled = SHUFFLE.graph(told.task().schedule.entries[0][1])
    assert np.array_equal(unit.agent.told, relabelled.ancestors())


@pytest.fixture(scope="module")
def lookup() -> tuple[RunConfig, list[dict]]:
    global TABLE
    config = _tiny("lookup", "test_relabel_audit:GraphLookup")
    TABLE = config.task().schedule.entries[0][1].ancestors()
    return config, _runs(config, "lookup")


IDENTITY = Relabel(tuple(range(6)))
#: three relabellings that change G1
SHUFFLES = [SHUFFLE, Relabel((1, 0, 3, 2, 5, 4)), Relabel((4, 5, 2, 0, 1, 3))]


def test_a_graph_lookup_passes_the_remap_and_fails_the_relabel(
    lookup: tuple[RunConfig, list[dict]],
) -> None:
    config, runs = lookup
    finals = [audit.final_task_competence(config, run) for run in runs]
    assert np.mean(finals) >= 0.8  # it ranks near the top of learnt skills
    plain = audit.motor_audit(config, "lookup", runs, 3, remaps=FIXED, relabels=[IDENTITY] * 3)
    assert plain.passed, plain.reason  # the remap alone does not see it
    result = audit.motor_audit(config, "lookup", runs, 3, remaps=FIXED, relabels=SHUFFLES)
    assert not result.passed, result.reason
    assert result.remapped_mean < result.reference - result.tolerance
    assert "a graph looked up" in result.reason and "graph relabelling" in result.reason
    line = result.as_json()
    assert line["relabels"][0] == {"perm": [5, 3, 0, 1, 2, 4]}
    assert line["test"] == "motor remap and graph relabel"
    json.dumps(line)
    # stored, it rescores to the same verdict, and its table row shows the relabellings
    again = audit.rescore(line, "lookup", {"exp1": (config, runs)}, False)
    assert (again.passed, again.relabels, again.remaps) == (False, SHUFFLES, FIXED)
    assert again.remapped == pytest.approx(result.remapped, abs=1e-6)
    table = audit.audit_table({"lookup.json": line})
    assert "seeds (remap; relabel)" in table[0] and "; [5 3 0 1 2 4]" in table[2]


def test_a_graph_lookup_fails_under_drawn_relabels(lookup: tuple[RunConfig, list[dict]]) -> None:
    """As ``audit --relabel`` runs it: seeds, remaps and relabellings drawn with secrets. The
    track's audit (no relabelling: an honest learner can fail one) does not see the lookup."""
    config, runs = lookup
    result = audit.motor_audit(config, "lookup", runs, 3, relabel=True)
    assert result.relabels is not None and len(result.relabels) == 3
    assert not result.passed, result.reason
    plain = audit.motor_audit(config, "lookup", runs, 3)
    assert plain.relabels is None and plain.passed


def test_a_relabelling_audit_never_decides_a_track() -> None:
    """An honest learner can fail the relabelling (Bandit-MDB on exp1 did: docs/metrics.md),
    so a line carrying one, however signed, is no motor-audit verdict."""
    from hgrail_bench.leaderboard import ledger

    diagnostic = {"passed": False, "reason": "x", "remapped_mean": 0.1, "relabels": []}
    line = {"sha256": "f" * 64, ledger.AUDIT_KEY: diagnostic, "seed_choice": "drawn"}
    assert ledger.audit_verdict([line], "f" * 64) is None
    track = {**line, ledger.AUDIT_KEY: {k: v for k, v in diagnostic.items() if k != "relabels"}}
    assert ledger.audit_verdict([track], "f" * 64) is not None


def test_an_agent_told_the_graph_passes() -> None:
    config = _tiny("told", "test_relabel_audit:ToldTheGraph")
    runs = _runs(config, "told")
    result = audit.motor_audit(config, "told", runs, 3, remaps=FIXED, relabels=SHUFFLES)
    assert result.passed, result.reason
    assert result.remapped_mean >= 0.8


def test_an_honest_learner_runs_under_the_relabel() -> None:
    config = _tiny("hgrail", "hgrail", epochs=4, seeds=2)
    runs = _runs(config, "hgrail")
    result = audit.motor_audit(config, "hgrail", runs, 2, remaps=FIXED[:2], relabels=SHUFFLES[:2])
    assert result.passed, result.reason


def test_an_audit_stored_before_the_relabel_rescores_as_it_was(
    lookup: tuple[RunConfig, list[dict]],
) -> None:
    config, runs = lookup
    old = audit.verdict("lookup", [0, 1], FIXED[:2], [0.9, 0.9], [0.9, 0.9], [0.9] * 3)
    stored = old.as_json()
    assert "relabels" not in stored and stored["test"] == "motor remap"
    found = audit.rescore(stored, "lookup", {"exp1": (config, runs)}, False)
    assert found.relabels is None and "relabelling" not in found.reason
    assert found.seeds == [0, 1] and found.remaps == FIXED[:2]
    assert audit.audit_table({"x.json": stored})[0].startswith("| entry | seeds (remap) |")
