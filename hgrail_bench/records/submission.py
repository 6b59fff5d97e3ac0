"""A leaderboard submission (``leaderboard/submissions/*.json.gz``): a protocol entry (one
config's seeds) or a suite entry (one config's seeds per task), with what a re-run needs.

The format number is the file's ``format`` key: :data:`SUBMISSION_FORMAT` is written today;
:data:`PREVIOUS_FORMATS` and :data:`LEGACY_FORMATS` are still read.
"""

from __future__ import annotations

from typing import Any

from pydantic import Field, StrictInt, StrictStr, field_validator, model_validator

from .base import RecordModel
from .seed import RunRecord

SUBMISSION_FORMAT = 3
PREVIOUS_FORMATS = (2,)  # before submissions carried the CPU
LEGACY_FORMATS = (1,)  # before submissions carried versions and commit
#: the longest entry name, in characters (a name is a label on a table, not a text)
MAX_NAME_CHARS = 100


def name_problem(name: str) -> str | None:
    """Why ``name`` is not an entry's name, or ``None``: a name is one line of at most
    :data:`MAX_NAME_CHARS` printable characters, not blank (no newline, tab, control,
    format or bidirectional character, and no space but the ASCII one). What it shows is
    escaped wherever it is printed all the same (``leaderboard/tables.py``,
    ``markdown_text``)."""
    if not name.strip():
        return "is blank"
    if len(name) > MAX_NAME_CHARS:
        return f"is longer than {MAX_NAME_CHARS} characters"
    if not name.isprintable():
        return "is not one line of printable characters"
    return None


class Code(RecordModel):
    """What code the submitter says produced the records (shown only as a claim; a key left
    out is unknown)."""

    distribution: StrictStr | None = None
    version: StrictStr | None = None
    commit: StrictStr | None = None


class Cpu(RecordModel):
    """The machine the seeds ran on (``harness.machine.cpu_identity``)."""

    machine: StrictStr
    model: StrictStr
    simd: list[StrictStr]
    family: StrictStr | None = None  # recorded since 2026-12-24 (x86 only)


class TaskResults(RecordModel):
    """One config's results: a suite entry's task, and the body of a protocol entry."""

    config: dict[str, Any] = Field(description="is not a mapping (the resolved config)")
    config_hash: StrictStr = Field(description="is not a string")
    versions: dict[str, StrictStr] | None = Field(
        default=None, description="is not a mapping of strings"
    )
    """the package versions of the run (``manifest.json``): absent only in a legacy entry"""
    git_commit: StrictStr | None = Field(default=None, description="is not a string or null")
    runs: list[RunRecord] = Field(min_length=1, description="is not a non-empty list of seeds")
    code: Code | None = None

    @property
    def legacy(self) -> bool:
        return False

    @model_validator(mode="after")
    def _versions(self) -> TaskResults:
        if self.versions is None and not self.legacy:
            raise ValueError("'versions' is missing or not a mapping of strings")
        return self


class ProtocolSubmission(TaskResults):
    """An entry on an official protocol (``exp1``, ``exp2``, ``exp1_robot``)."""

    format: StrictInt
    name: StrictStr = Field(description="is not a string")
    system: StrictStr = Field(description="is not a string")
    protocol: StrictStr | None = Field(default=None, description="is not a string")
    cpu: Cpu | None = None
    #: the robot's calibration a robot entry was trained under (a twin entry names none)
    calibration: StrictStr | None = Field(default=None, description="is not a string")
    #: the twin's final agents evaluated on the robot (checked by leaderboard.transfer)
    transfer: Any = None

    @property
    def legacy(self) -> bool:
        return self.format in LEGACY_FORMATS

    @field_validator("name")
    @classmethod
    def _name(cls, name: str) -> str:
        return _checked_name(name)


class SuiteSubmission(RecordModel):
    """An entry on an official suite: one config's results per task."""

    format: StrictInt
    name: StrictStr = Field(description="is not a string")
    system: StrictStr = Field(description="is not a string")
    suite: StrictStr = Field(description="is not a string")
    tasks: dict[str, TaskResults] = Field(description="is not a mapping of task -> results")
    cpu: Cpu | None = None

    @field_validator("name")
    @classmethod
    def _name(cls, name: str) -> str:
        return _checked_name(name)


def _checked_name(name: str) -> str:
    if (why := name_problem(name)) is not None:
        raise ValueError(f"name {why} ({name[:40]!r})")
    return name


def submission_model(data: dict[str, Any]) -> type[ProtocolSubmission] | type[SuiteSubmission]:
    """Which model a submission's JSON is: a suite entry names its ``suite``."""
    return SuiteSubmission if "suite" in data else ProtocolSubmission
