"""Metrics on hand-made curves whose answers are known."""

from __future__ import annotations

import numpy as np
import pytest

from hgrail_bench.harness.config import parse_config
from hgrail_bench.harness.metrics import (
    aggregate,
    aggregate_metrics,
    curve_metrics,
    depth_curves,
    iqm,
    mean_curve_crossing,
    summarize,
    train_success_curve,
)

EPOCHS = [0, 10, 20, 30, 40, 50, 60, 70, 80, 90, 100]


def test_final_auc_and_epochs_to_90_reached() -> None:
    values = [0.0, 0.2, 0.5, 0.9, 1.0, 1.0, 1.0, 1.0, 1.0, 0.5, 1.0]
    m = curve_metrics(EPOCHS, values, total_epochs=100, change_epochs=[])
    assert m["final"] == 1.0  # 11 evaluations x 0.1 -> the last one
    assert m["auc"] == pytest.approx(sum(values) / 11)
    assert m["epochs_to_90"] == 30  # 0.9 itself counts as reached
    assert m["reached"] == 1.0
    assert "drop" not in m


def test_final_fraction_rounds_to_a_count() -> None:
    values = [0.0] * 8 + [0.4, 0.6, 0.8]
    m = curve_metrics(EPOCHS, values, 100, [], final_fraction=0.3)  # 3.3 -> last 3
    assert m["final"] == pytest.approx(0.6)


def test_never_reached_counts_as_the_whole_run() -> None:
    m = curve_metrics(EPOCHS, [0.5] * 11, total_epochs=100, change_epochs=[])
    assert m["epochs_to_90"] == 100
    assert m["reached"] == 0.0


def test_threshold_tolerates_float_means() -> None:
    # 9 of 10 goals, as a mean, is 0.8999999999999999 or so on some paths.
    m = curve_metrics([0, 10], [0.0, np.mean([1.0] * 9 + [0.0])], 10, [], threshold=0.9)
    assert m["epochs_to_90"] == 10


def test_sustained_waits_for_the_level_to_hold() -> None:
    # First hit at 30, a dip at 50: the level holds only from 60 on.
    values = [0.0, 0.2, 0.5, 0.9, 1.0, 0.8, 1.0, 1.0, 0.9, 1.0, 1.0]
    m = curve_metrics(EPOCHS, values, 100)
    assert m["epochs_to_90"] == 30
    assert m["epochs_to_90_sustained"] == 60
    assert m["sustained"] == 1.0


def test_sustained_never_when_the_end_is_below() -> None:
    values = [0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.5]
    m = curve_metrics(EPOCHS, values, 100)
    assert m["epochs_to_90"] == 10
    assert m["epochs_to_90_sustained"] == 100
    assert m["sustained"] == 0.0


def test_sustained_is_read_before_the_first_change() -> None:
    # Held from 20 until the change at 50; what the new graph does later is recovery's part.
    values = [0.0, 0.5, 1.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]
    m = curve_metrics(EPOCHS, values, 100, [50])
    assert m["epochs_to_90_sustained"] == 20


def test_mean_curve_crossing_differs_from_the_mean_of_first_hits() -> None:
    # Two seeds: one up at 10, one at 40. First hits average 25; the mean curve is at 0.5 until
    # both are up, so it crosses 0.9 at 40.
    epochs = [0, 10, 20, 30, 40]
    curves = [[0.0, 1.0, 1.0, 1.0, 1.0], [0.0, 0.0, 0.0, 0.0, 1.0]]
    crossing = mean_curve_crossing(epochs, curves, 40, n_boot=500)
    assert crossing["value"] == 40 and crossing["reached"] == 1.0
    lo, hi = crossing["ci95"]
    assert lo == 10 and hi == 40  # resamples of one seed twice cross at 10 or 40
    per_seed = [curve_metrics(epochs, c, 40)["epochs_to_90"] for c in curves]
    assert np.mean(per_seed) == 25


def test_mean_curve_that_never_crosses_counts_the_run() -> None:
    crossing = mean_curve_crossing([0, 10], [[0.0, 0.5], [0.0, 1.0]], 10, n_boot=100)
    assert crossing == {"value": 10.0, "ci95": [10.0, 10.0], "reached": 0.0}


def test_drop_and_recovery() -> None:
    # Change at 50: the evaluation at 50 already runs on the new graph.
    values = [0.0, 0.5, 1.0, 1.0, 1.0, 0.3, 0.1, 0.6, 0.9, 1.0, 1.0]
    m = curve_metrics(EPOCHS, values, 100, [50])
    assert m["drop"] == pytest.approx(1.0 - 0.1)  # value at 40 minus the window's minimum
    assert m["level_before"] == m["fell"] == 1.0
    assert m["recovery_epochs"] == 80 - 50
    assert m["recovered"] == 1.0
    assert m["epochs_to_90"] == 20  # the first time, whatever happens later
    assert m["final"] == 1.0  # the end of the whole run


def test_one_late_dip_does_not_move_the_recovery() -> None:
    # Falls at the change, back at 60, one dip at 120 long after: recovery is 10, not 80,
    # and the drop is the window's (50-90), not the late dip's.
    epochs = list(range(0, 160, 10))
    values = [0.0, 1.0, 1.0, 1.0, 1.0, 0.5, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0]
    m = curve_metrics(epochs, values, 150, [50])
    assert m["recovery_epochs"] == 10
    assert m["drop"] == pytest.approx(0.5)


def test_a_curve_that_never_falls_recovers_at_once() -> None:
    # Always at or above 0.9, the minimum (0.9) late: back at once, nothing to get back to.
    values = [0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.9]
    m = curve_metrics(EPOCHS, values, 100, [50])
    assert m["drop"] == 0.0
    assert m["level_before"] == 1.0 and m["fell"] == 0.0
    assert m["recovery_epochs"] == 0.0 and m["recovered"] is None


def test_a_curve_below_the_level_before_the_change_cannot_fall() -> None:
    values = [0.0, 0.3, 0.3, 0.3, 0.3, 0.2, 0.3, 0.3, 0.3, 0.3, 0.3]
    m = curve_metrics(EPOCHS, values, 100, [50])
    assert m["drop"] == pytest.approx(0.1)
    assert m["level_before"] == 0.0 and m["fell"] == 0.0
    assert m["recovery_epochs"] is None


def test_a_dip_after_the_window_is_not_a_drop() -> None:
    values = [0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0]
    m = curve_metrics(EPOCHS, values, 100, [50], drop_window=30)  # window 50, 60, 70
    assert m["fell"] == 0.0 and m["recovery_epochs"] == 0.0


def test_no_recovery_counts_the_remaining_span() -> None:
    values = [0.0, 0.5, 1.0, 1.0, 1.0, 0.3, 0.1, 0.6, 0.5, 0.6, 0.7]
    m = curve_metrics(EPOCHS, values, 100, [50])
    assert m["recovery_epochs"] == 50
    assert m["recovered"] == 0.0


def test_recovery_is_counted_from_the_first_fall() -> None:
    # Above the threshold at the change, then a fall inside the window.
    values = [0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.2, 0.5, 1.0, 1.0, 1.0]
    m = curve_metrics(EPOCHS, values, 100, [50])
    assert m["drop"] == pytest.approx(0.8)
    assert m["recovery_epochs"] == 80 - 50


def test_two_changes_each_scored_in_its_own_segment() -> None:
    values = [0.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 0.5, 0.4, 0.6, 0.7]
    m = curve_metrics(EPOCHS, values, 100, [30, 70])
    assert m["drop@30"] == m["drop"] == 1.0
    assert m["recovery_epochs@30"] == m["recovery_epochs"] == 10
    assert m["drop@70"] == pytest.approx(1.0 - 0.4)
    assert m["recovery_epochs@70"] == 30  # never: the rest of the run
    assert m["recovered@70"] == 0.0


def test_two_changes_one_unhurt() -> None:
    values = [0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0]
    m = curve_metrics(EPOCHS, values, 100, [30, 70])
    assert m["fell@30"] == 0.0 and m["recovery_epochs@30"] == 0.0
    assert m["fell@70"] == 1.0 and m["recovery_epochs@70"] == 10


def test_recovery_stops_at_the_next_change() -> None:
    values = [0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0]
    m = curve_metrics(EPOCHS, values, 100, [30, 70])
    assert m["recovery_epochs@30"] == 40  # recovered only at 70, under the next graph
    assert m["recovered@30"] == 0.0


def test_measured_epochs_place_training_blocks() -> None:
    # A training block ending at 50 measured epochs 40-49: still the old graph.
    x = [10, 20, 30, 40, 50, 60]
    y = [0.5, 1.0, 1.0, 1.0, 1.0, 0.2]
    m = curve_metrics(x, y, 60, [50], measured_epochs=[e - 1 for e in x])
    assert m["drop"] == pytest.approx(0.8)
    assert m["recovery_epochs"] == 10  # never: 60 - 50
    assert m["recovered"] == 0.0


def test_recovery_is_aggregated_over_the_seeds_at_level() -> None:
    fell = [0.0, 1.0, 1.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0]  # back in 10
    unhurt = [0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]  # back at once: 0
    agg = aggregate_metrics([curve_metrics(EPOCHS, v, 100, [50]) for v in (fell, unhurt)], 100)
    recovery = agg["recovery_epochs"]
    assert recovery["mean"] == 5.0 and recovery["per_seed"] == [10.0, 0.0]
    assert recovery["fell"] == 0.5 and recovery["recovered"] == 1.0
    assert recovery["level_before"] == 1.0
    low = [0.0] * 11
    never = aggregate_metrics([curve_metrics(EPOCHS, low, 100, [50])], 100)
    assert never["recovery_epochs"] == {"per_seed": [None], "level_before": 0.0, "fell": 0.0}


def test_bootstrap_of_a_constant_is_the_constant() -> None:
    agg = aggregate([0.7] * 20, n_boot=1000)
    assert agg["mean"] == pytest.approx(0.7)
    assert agg["ci95"] == [pytest.approx(0.7), pytest.approx(0.7)]
    assert agg["iqm"] == pytest.approx(0.7)


def test_bootstrap_is_reproducible_and_brackets_the_mean() -> None:
    values = np.random.default_rng(3).random(20).tolist()
    a, b = aggregate(values, n_boot=2000, seed=5), aggregate(values, n_boot=2000, seed=5)
    assert a == b
    lo, hi = a["ci95"]
    assert lo < a["mean"] < hi
    assert a["per_seed"] == values


def test_iqm_of_known_lists() -> None:
    assert iqm([1, 2, 3, 4, 5, 6, 7, 8]) == pytest.approx(4.5)  # mean of 3, 4, 5, 6
    assert iqm([100, 0, 2, 1, 3]) == pytest.approx(2.0)  # one cut each side
    assert iqm([5.0]) == 5.0


def test_flags_become_fractions() -> None:
    per_seed = [
        curve_metrics([0, 10], [0.0, 1.0], 10, []),
        curve_metrics([0, 10], [0.0, 0.0], 10, []),
    ]
    agg = aggregate_metrics(per_seed, n_boot=100)
    assert agg["epochs_to_90"]["reached"] == 0.5
    assert agg["epochs_to_90"]["mean"] == 10.0
    assert "reached" not in agg


def _records(success: list[list[int]], evals: list[tuple[int, list[int]]]) -> dict:
    return {
        "buttons": ["a", "b"],
        "train": {"success": success},
        "evals": [
            {"epoch": e, "task": t, "skill": t, "task_competence": -1.0, "scalars": {}}
            for e, t in evals
        ],
    }


def test_train_success_is_averaged_over_blocks() -> None:
    records = _records([[1, 0]] * 2 + [[1, 1]] * 2, [])
    x, y, m = train_success_curve(records, [0, 2, 4])
    assert x == [2, 4]
    assert y == [0.5, 1.0]
    assert m == [1, 3]


def test_summarize_recomputes_from_outcomes() -> None:
    config = parse_config(
        {
            "seeds": 2,
            "protocol": {"epochs": 4, "eval_every": 2, "trials_per_epoch": 2},
            "systems": {"random": {}},
            "world": {
                "buttons": {"a": [0.0, -0.2, 0.9], "b": [0.1, -0.2, 0.9]},
                "schedule": [{"from_epoch": 0, "graph": {}}],
            },
        }
    )
    evals = [(0, [0, 0]), (2, [1, 0]), (4, [1, 1])]
    records = [_records([[1, 0]] * 4, evals) for _ in range(2)]
    for r in records:
        r["evals"][-1]["scalars"] = {"curriculum_recall": 1.0, "other": 3.0}
    for r in records:
        for e in r["evals"][:-1]:
            e["scalars"] = {"curriculum_recall": 0.5}
    summary = summarize(config, {"random": records})["random"]
    assert summary["seeds"] == 2
    # The stored task_competence of -1 is ignored: recomputed from the 0/1 outcomes.
    assert summary["task_competence"]["final"]["mean"] == 1.0
    assert summary["task_competence"]["epochs_to_90"]["mean"] == 4
    assert summary["per_goal"]["skill_competence"]["a"]["epochs_to_90"]["mean"] == 2
    assert summary["per_goal"]["task_competence"]["b"]["final"]["mean"] == 1.0
    assert summary["train_success"]["auc"]["mean"] == 0.5
    assert set(summary["curriculum_recall"]) == {"final", "auc", "epochs_to_90"}
    assert "other" not in summary


def test_summary_labels_the_three_epochs_to_90_and_scores_executed_chains() -> None:
    config = parse_config(
        {
            "seeds": 2,
            "protocol": {"epochs": 4, "eval_every": 2, "trials_per_epoch": 2},
            "systems": {"random": {}},
            "world": {
                "buttons": {"a": [0.0, -0.2, 0.9], "b": [0.1, -0.2, 0.9]},
                "schedule": [{"from_epoch": 0, "graph": {"b": ["a"]}}],
            },
        }
    )
    records = [_records([[1, 0]] * 4, [(0, [0, 0]), (2, [1, 1]), (4, [1, 0])]) for _ in range(2)]
    records[1]["evals"][1]["task"] = [1, 0]
    for r in records:  # asked for b: a lit first (the edge), then b; asked for a: a at once
        for e in r["evals"]:
            e["task_lit_order"] = [[0], [0, 1] if e["task"][1] else [0]]
    task = summarize(config, {"random": records})["random"]["task_competence"]
    assert task["epochs_to_90"]["per_seed"] == [2.0, 4.0]
    assert task["epochs_to_90_sustained"]["per_seed"] == [4.0, 4.0]  # a's drop at 4: never
    assert task["epochs_to_90_sustained"]["sustained"] == 0.0
    assert task["epochs_to_90_mean_curve"]["value"] == 4.0  # mean curve 0, 0.75, 0.5: never
    assert task["epochs_to_90_mean_curve"]["reached"] == 0.0
    summary = summarize(config, {"random": records})["random"]
    assert summary["curriculum_executed_precision"]["final"]["mean"] == 1.0
    assert summary["curriculum_executed_recall"]["final"]["mean"] == 0.0  # b not lit at 4
    assert summary["curriculum_executed_recall"]["auc"]["mean"] == pytest.approx(0.5 / 3)


def test_competence_by_depth_follows_the_graph_in_force() -> None:
    # a, b, c: first b <- a and c <- b (depths 0, 1, 2); from epoch 2 nothing depends on anything
    config = parse_config(
        {
            "seeds": 1,
            "protocol": {"epochs": 4, "eval_every": 2, "trials_per_epoch": 2},
            "systems": {"random": {}},
            "world": {
                "buttons": {"a": [0.0, -0.2, 0.9], "b": [0.1, -0.2, 0.9], "c": [0.2, -0.2, 0.9]},
                "schedule": [
                    {"from_epoch": 0, "graph": {"b": ["a"], "c": ["b"]}},
                    {"from_epoch": 2, "graph": {}},
                ],
            },
        }
    )
    records = _records([[1, 0]] * 4, [(0, [1, 1, 0]), (2, [1, 0, 0]), (4, [1, 1, 0])])
    records["buttons"] = ["a", "b", "c"]
    curves = depth_curves(config, records, "task")
    # epoch 0: depth 0 = a, 1 = b, 2 = c; from epoch 2 every button has depth 0
    assert curves == {0: ([0, 2, 4], [1.0, 1 / 3, 2 / 3]), 1: ([0], [1.0]), 2: ([0], [0.0])}
    by_depth = summarize(config, {"random": [records]})["random"]["by_depth"]
    assert set(by_depth) == {"task_competence", "skill_competence"}
    assert by_depth["task_competence"]["0"]["final"]["mean"] == pytest.approx(2 / 3)
    assert by_depth["task_competence"]["2"]["final"]["mean"] == 0.0
