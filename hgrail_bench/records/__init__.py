"""The records' one contract: every file the benchmark writes as evidence, declared once as a
typed, versioned model.

- :mod:`.seed`: a seed's raw records (``raw/<system>/seed_<k>.json``: its training log and
  evaluations), version :data:`RECORDS_VERSION` (the files carry no version key);
- :mod:`.evaluation`: a final agent evaluated again (on another backend), and a submission's
  transfer block of such evaluations;
- :mod:`.submission`: a leaderboard entry and its runs, version :data:`SUBMISSION_FORMAT`
  (the files' ``format`` key).

The protocol writes records through these models, the leaderboard validates submissions
with them; :func:`first_problem` turns a refusal into one line naming the field path.
This package is the bottom layer: it imports nothing else of ``hgrail_bench`` but errors.
"""

from .base import Number, Outcome, Problem, RecordModel, first_problem, short_repr
from .evaluation import SeedEvaluation, StoredEvaluation, TransferBlock
from .seed import RECORDS_VERSION, EvalRecord, RunRecord, TrainLog, empty_record
from .submission import (
    LEGACY_FORMATS,
    PREVIOUS_FORMATS,
    SUBMISSION_FORMAT,
    Code,
    Cpu,
    ProtocolSubmission,
    SuiteSubmission,
    TaskResults,
    submission_model,
)

__all__ = [
    "LEGACY_FORMATS",
    "PREVIOUS_FORMATS",
    "RECORDS_VERSION",
    "SUBMISSION_FORMAT",
    "Code",
    "Cpu",
    "EvalRecord",
    "Number",
    "Outcome",
    "Problem",
    "ProtocolSubmission",
    "RecordModel",
    "RunRecord",
    "SeedEvaluation",
    "StoredEvaluation",
    "SuiteSubmission",
    "TaskResults",
    "TrainLog",
    "TransferBlock",
    "empty_record",
    "first_problem",
    "short_repr",
    "submission_model",
]
