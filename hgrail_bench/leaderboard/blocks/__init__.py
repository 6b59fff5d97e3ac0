"""The results blocks of ``README.md`` and ``docs/`` (the syntax of each kind is in
``leaderboard/results_docs.py``, which renders them): the block parser (``parse.py``), and
one module per family of blocks: the tables of the submissions (``entries.py``: protocol,
paired, suite), the blocks of committed results files (``result_files.py``: run, retention,
tuning, seeds), of the benches' JSON (``benches.py``: kinematic-bench, robot-bench,
fidelity, learners, scale-bench, runs) and of the motor-remap audit (``audit.py``)."""
