"""Lets pytest import ``hgrail_novelty`` from this folder without installing it (pytest puts
the folder of a ``conftest.py`` on ``sys.path``)."""
