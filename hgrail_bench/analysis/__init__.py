"""The analysis: aggregates across tasks, reports and comparisons, goal-selection traces,
tuning choices, the twin's fidelity and the speed benches, all read from runs' records.

It imports the harness (and below), never the leaderboard or the command line.
"""
