"""The leaderboard: the official protocols and the submission format (``schema``), making,
verifying and ranking submissions (``submissions``), re-runs and their ledger (``replicate``,
``ledger``), tracks, the robot's transfer scores, the tables, the suites' section and the page,
the reference entries, the results docs generated from all of it, and the agent checker.

It imports the analysis (and below), never the command line.
"""
