"""What every record model shares: strict validation (as the configs'), and a refusal told
as one line naming the field path."""

from __future__ import annotations

import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, PlainValidator, ValidationError
from pydantic_core import PydanticCustomError


class RecordModel(BaseModel):
    """A record as JSON holds it: no key beyond the declared ones, and no conversion (``1``
    is not read as ``1.0`` or ``true``, and what is dumped is what was read)."""

    # frozen: a record read is evidence; a reader that wants another one builds it
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)

    def as_json(self) -> dict[str, Any]:
        """The record as plain JSON data: every field set, and none that was left out (a
        record made before an optional field existed dumps without it)."""
        return self.model_dump(mode="python", exclude_unset=True)


def _number(value: Any) -> int | float:
    # a bool is an int to Python but not a number of a record (the runner never writes one)
    if type(value) in (int, float):
        return typing.cast(int | float, value)
    raise PydanticCustomError("number", "not a number (an int or a float, never a bool)")


def _outcome(value: Any) -> int | float:
    if type(value) in (int, float) and value in (0, 1):
        return typing.cast(int | float, value)
    raise PydanticCustomError("outcome", "not an outcome (0 or 1, an int or a float)")


#: an int or a float as JSON wrote it (kept as it came: 1 stays 1, 1.0 stays 1.0), never a bool
Number = Annotated[int | float, PlainValidator(_number)]
#: one trial's or one goal's result: the number 0 or 1, int or float, never a bool
Outcome = Annotated[int | float, PlainValidator(_outcome)]


class _Limits(dict[str, object]):
    """Placeholders a description names that the caller did not give stay named
    (``<trial_steps>``)."""

    def __missing__(self, key: str) -> str:
        return f"<{key}>"


@dataclass(frozen=True)
class Problem:
    """The first thing wrong with a record.

    :param kind: ``"unknown"`` (a key the model does not declare), ``"missing"`` (a required
        key absent) or ``"value"`` (a value of the wrong type, range or shape).
    :param loc: where, from the validated object's root (keys and list indices).
    :param field: the model fields along ``loc`` (without indices or mapping keys).
    :param reason: the field's description (what it holds), or pydantic's message.
    :param value: the offending value (``None`` for a missing key).
    :param known: the keys the model at that place declares.
    :param rule: whether ``reason`` is a model's own rule (a cross-field check: it names the
        fields itself) rather than what one field holds.
    """

    kind: str
    loc: tuple[int | str, ...]
    field: tuple[str, ...]
    reason: str
    value: Any
    known: tuple[str, ...] = ()
    rule: bool = False

    @property
    def path(self) -> str:
        return ".".join(str(part) for part in self.loc)

    def line(self) -> str:
        """One line: ``train.success.2.1 is True: holds values other than ...``."""
        if self.kind == "unknown":
            parent = ".".join(str(part) for part in self.loc[:-1])
            return f"{parent + ' ' if parent else ''}has an unknown key {self.loc[-1]!r}"
        if self.kind == "missing":
            return f"{self.path} is missing"
        return f"{self.path} is {short_repr(self.value)}: {'.'.join(self.field)} {self.reason}"


def short_repr(value: Any, width: int = 40) -> str:
    text = repr(value)
    return text if len(text) <= width else text[: width - 3] + "..."


def _model_in(annotation: Any) -> type[BaseModel] | None:
    """The record model an annotation holds (``X``, ``list[X]``, ``dict[str, X]``,
    ``X | None``), if any."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    if typing.get_origin(annotation) in (Annotated,):
        return _model_in(typing.get_args(annotation)[0])
    for arg in typing.get_args(annotation):
        if arg is not types.NoneType and (found := _model_in(arg)) is not None:
            return found
    return None


def first_problem(
    error: ValidationError, model: type[BaseModel], limits: Mapping[str, object] | None = None
) -> Problem:
    """The first error of ``error`` (raised validating ``model``) as a :class:`Problem`;
    ``{placeholders}`` in a field's description are filled from ``limits`` (``trial_steps``,
    ``goals``, ``last_goal``)."""
    first = error.errors()[0]
    loc = tuple(first["loc"])
    current: type[BaseModel] | None = model
    field: list[str] = []
    description: str | None = None
    for part in loc:
        if current is not None and isinstance(part, str) and part in current.model_fields:
            info = current.model_fields[part]
            field.append(part)
            description = info.description
            current = _model_in(info.annotation)
    # an unknown key's neighbours: the keys of the model it was found in
    known = tuple(sorted(current.model_fields)) if current is not None else ()
    if first["type"] == "extra_forbidden":
        return Problem("unknown", loc, tuple(field), "is not a declared key", first["input"], known)
    if first["type"] == "missing":
        return Problem("missing", loc, tuple(field), "is missing", None, known)
    # a rule of a model (a cross-field check) says itself what is wrong; a field's type or
    # range is told by what the field holds
    rule = first["type"] == "value_error"
    if rule:
        reason = str(first["msg"]).removeprefix("Value error, ")
    elif first["type"] in ("model_type", "dict_type", "model_attributes_type"):
        reason = "is not a mapping"  # a whole record (or table) where one belongs
    elif description is None:
        reason = f"is invalid: {first['msg']}"
    else:
        reason = description.format_map(_Limits(limits or {}))
    return Problem("value", loc, tuple(field), reason, first["input"], known, rule)
