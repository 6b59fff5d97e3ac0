"""The harness: configs and systems, the protocol, run directories, the runner, evaluation,
suites and the scores every run stores (``docs/development.md``, "Layers").

It imports the world (``envs``) and the agents, never the analysis, the leaderboard or the
command line.
"""
