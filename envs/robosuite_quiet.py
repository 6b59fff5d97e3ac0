"""robosuite's start-up warnings, which say nothing about this benchmark, filtered out.

Importing robosuite logs five warnings: no private macro file, robosuite_models and mink not
installed (other robots and the GR1 IK, which the Baxter task never uses). robosuite sets its
logger's level when it creates it, so a level set beforehand does not hold; a filter does.
Its INFO lines (one "Loading controller configuration" per world made) pass only with
``--verbose`` (the environment variable :data:`VERBOSE_ENV`, which worker processes inherit);
its warnings and errors, and our own logging, pass.
"""

from __future__ import annotations

import logging
import os

#: set to "1" (``hgrail-bench --verbose``) to see robosuite's INFO lines
VERBOSE_ENV = "HGRAIL_BENCH_VERBOSE"

IRRELEVANT_STARTUP = (
    "No private macro file found",
    "It is recommended to use a private macro file",
    "To setup, run: python",
    "Could not import robosuite_models",
    "Could not load the mink-based whole-body IK",
)


def _relevant(record: logging.LogRecord) -> bool:
    if str(record.msg).startswith(IRRELEVANT_STARTUP):
        return False
    return record.levelno >= logging.WARNING or os.environ.get(VERBOSE_ENV) == "1"


def quiet_robosuite_startup() -> None:
    """Install the filter on robosuite's logger (call before importing robosuite; idempotent)."""
    logger = logging.getLogger("robosuite_logs")
    if _relevant not in logger.filters:
        logger.addFilter(_relevant)
