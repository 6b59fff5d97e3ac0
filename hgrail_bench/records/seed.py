"""One seed's raw records, as the protocol writes them (``raw/<system>/seed_<k>.json``): who
ran (system, type, seed), what training did trial by trial, and every frozen evaluation.

The JSON files carry no version key (adding one would change every record's bytes); their
version is :data:`RECORDS_VERSION`, and a change of these models bumps it.
"""

from __future__ import annotations

from typing import Annotated, Any

from pydantic import Field, StrictInt, StrictStr, field_validator, model_validator
from pydantic_core import PydanticCustomError

from .base import Number, Outcome, RecordModel

#: the version of the raw-record format these models declare (a field added, removed or
#: retyped bumps it; docs/development.md, "Records")
RECORDS_VERSION = 1

GoalIndex = Annotated[StrictInt, Field(ge=0)]
GOAL_INDICES = "holds values other than goal indices 0..{last_goal}"


class TrainLog(RecordModel):
    """The training epochs, one row per epoch and one entry per trial in each row."""

    goal: list[list[GoalIndex]] = Field(description=GOAL_INDICES)
    """the goal the system chose for each trial"""
    target: list[list[GoalIndex]] = Field(description=GOAL_INDICES)
    """the goal the trial served (the chosen one, or the target it is a step towards)"""
    success: list[list[Annotated[StrictInt, Field(ge=0, le=1)]]] = Field(
        description="holds values other than the integers 0/1"
    )
    """whether the trial's goal lit (0/1 ints: the runner never writes a bool)"""
    steps: list[list[Annotated[StrictInt, Field(ge=1)]]] = Field(
        description="holds values other than integers 1..{trial_steps}"
    )
    """how many control steps the trial took"""

    @model_validator(mode="after")
    def _one_shape(self) -> TrainLog:
        # the four logs are one table: every trial has a goal, a target, a result and steps
        epochs = len(self.goal)
        for key in ("target", "success", "steps"):
            rows: list[list[int]] = getattr(self, key)
            if len(rows) != epochs:
                raise ValueError(f"train.{key} has {len(rows)} epochs, train.goal {epochs}")
            for epoch, (row, goals) in enumerate(zip(rows, self.goal, strict=True)):
                if len(row) != len(goals):
                    raise ValueError(
                        f"train.{key}.{epoch} has {len(row)} trials, train.goal.{epoch} "
                        f"has {len(goals)}"
                    )
        return self


class EvalRecord(RecordModel):
    """One frozen evaluation (``protocol.evaluate``): per goal, whether the task (from a reset
    world, the system's own sequencing) and the skill (preconditions lit) succeeded."""

    epoch: Annotated[StrictInt, Field(ge=0)] = Field(description="is not an epoch (0 or more)")
    """the epochs trained before it"""
    task: list[Outcome] = Field(description="is not {goals} outcomes of 0/1")
    """task competence per goal"""
    skill: list[Outcome] = Field(description="is not {goals} outcomes of 0/1")
    """skill competence per goal"""
    task_competence: Number = Field(description="is not a number")
    """the mean of ``task`` (readers recompute it from the outcomes)"""
    skill_competence: Number = Field(description="is not a number")
    """the mean of ``skill``"""
    scalars: dict[str, Number] = Field(default_factory=dict, description="are not numbers")
    """what the system reports of itself (``Agent.scalars``) and the curriculum scores"""
    task_subgoals: list[list[GoalIndex]] | None = Field(default=None, description=GOAL_INDICES)
    """per goal, the goal executed in each task trial (absent in records made before
    executed chains were kept)"""
    task_lit_order: list[list[GoalIndex]] | None = Field(default=None, description=GOAL_INDICES)
    """per goal, the buttons in the order they first lit in its task trials (absent as
    ``task_subgoals``)"""

    @field_validator("task_subgoals", "task_lit_order", mode="before")
    @classmethod
    def _absent_not_null(cls, value: Any) -> Any:
        # absent (an older record) is allowed; a null would hide the chains of a new one
        if value is None:
            raise PydanticCustomError("null", "null (leave the key out of a record without chains)")
        return value

    @model_validator(mode="after")
    def _chains(self) -> EvalRecord:
        # every goal's trials execute at least one goal; a button lights at most once
        if self.task_subgoals is not None and any(not row for row in self.task_subgoals):
            raise ValueError("task_subgoals holds a list of the wrong length (an empty one)")
        if self.task_lit_order is not None and any(
            len(set(row)) != len(row) for row in self.task_lit_order
        ):
            raise ValueError("task_lit_order lists a button twice")
        return self


class RunRecord(RecordModel):
    """One seed of one system: ``raw/<system>/seed_<k>.json``, and an entry of a
    submission's ``runs``."""

    system: StrictStr = Field(description="is not a string (the system's name in the config)")
    type: StrictStr = Field(description="is not a string (the system's type)")
    seed_index: Annotated[StrictInt, Field(ge=0)] = Field(
        description="is not a seed index (an integer from 0)"
    )
    buttons: list[StrictStr] = Field(description="is not a list of button names")
    epochs_done: Annotated[StrictInt, Field(ge=0)] = Field(
        description="is not a number of epochs (an integer from 0)"
    )
    train: TrainLog
    evals: list[EvalRecord] = Field(description="is not a list of evaluations")
    config_hash: StrictStr | None = Field(default=None, description="is not a string")
    """the hash of the run's config (written when the seed is stored; absent in a checkpoint)"""

    @model_validator(mode="after")
    def _epochs(self) -> RunRecord:
        if len(self.train.goal) != self.epochs_done:
            raise ValueError(
                f"train has {len(self.train.goal)} epochs, but epochs_done is {self.epochs_done}"
            )
        return self


def empty_record(system: str, system_type: str, seed_index: int, buttons: list[str]) -> RunRecord:
    """A seed's records before its first epoch."""
    return RunRecord(
        system=system,
        type=system_type,
        seed_index=seed_index,
        buttons=buttons,
        epochs_done=0,
        train=TrainLog(goal=[], target=[], success=[], steps=[]),
        evals=[],
    )
