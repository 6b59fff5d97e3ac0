"""A final agent evaluated again (``hgrail-bench evaluate DIR --backend B``): the stored result
(``evaluations/<backend>/<system>/seed_<k>.json``) and its part in a submission's
``transfer`` block.

Versioned with the raw records (:data:`~hgrail_bench.records.seed.RECORDS_VERSION`): the
files carry no version key.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import Field, StrictInt, StrictStr

from .base import Number, Outcome, RecordModel


class SeedEvaluation(RecordModel):
    """One seed's final agent evaluated by the protocol's evaluation (``protocol.evaluate``)."""

    seed_index: Annotated[StrictInt, Field(ge=0)] = Field(
        description="is not a seed index (an integer from 0)"
    )
    epoch: Annotated[StrictInt, Field(ge=0)] = Field(description="is not an epoch (0 or more)")
    """the epochs the agent trained (the run's last)"""
    task: list[Outcome] = Field(description="is not {goals} outcomes of 0/1")
    skill: list[Outcome] = Field(description="is not {goals} outcomes of 0/1")
    task_competence: Number = Field(description="is not a number")
    skill_competence: Number = Field(description="is not a number")


class StoredEvaluation(SeedEvaluation):
    """What ``evaluate`` stores: the evaluation, where it ran and what the training backend's
    last evaluation gave."""

    system: StrictStr
    trained_on: StrictStr
    backend: StrictStr
    #: the backend's calibration (absent in results made before calibrations were named)
    calibration: StrictStr | None = None
    trained_backend_task_competence: Number
    trained_backend_skill_competence: Number


class TransferBlock(RecordModel):
    """A submission's ``transfer``: every submitted seed's final agent on the robot."""

    backend: StrictStr = Field(description="is not a string")
    calibration: StrictStr = Field(description="is not a string")
    seeds: list[SeedEvaluation] = Field(description="is not a list of evaluations")
