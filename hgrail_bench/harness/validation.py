"""Validation errors as one line, and the merge of a config's values over defaults: what both
the config's parser (``config.py``) and the sandbox's child (``sandbox_child.py``) need, a
module of its own so that neither imports the other."""

from __future__ import annotations

import difflib
from collections.abc import Mapping, Sequence
from types import UnionType
from typing import Any, Union, get_args, get_origin

from pydantic import BaseModel, ValidationError

from ..errors import ConfigError


def _format_loc(loc: Sequence[int | str]) -> str:
    return ".".join(str(part) for part in loc)


def _model_fields_at(root: type[BaseModel], loc: Sequence[int | str]) -> list[str]:
    """The field names of the model that ``loc`` reaches from ``root`` through fields, dict
    values and list items (empty where it reaches no model)."""

    def model_of(annotation: Any) -> type[BaseModel] | None:
        if isinstance(annotation, type) and issubclass(annotation, BaseModel):
            return annotation
        if get_origin(annotation) in (Union, UnionType):
            return next(filter(None, map(model_of, get_args(annotation))), None)
        return None

    annotation: Any = root
    for part in loc:
        model, origin = model_of(annotation), get_origin(annotation)
        if model is not None and isinstance(part, str) and part in model.model_fields:
            annotation = model.model_fields[part].annotation
        elif origin in (dict, list, tuple) and get_args(annotation):
            annotation = get_args(annotation)[-1]  # a dict's value, a list's item
        else:
            return []
    model = model_of(annotation)
    return list(model.model_fields) if model is not None else []


def _unknown_key(loc: Sequence[int | str], known: Sequence[str]) -> ConfigError:
    """An unknown key at ``loc``, with the closest known one (a typo) or the known ones."""
    key = str(loc[-1])
    close = difflib.get_close_matches(key, known, n=1, cutoff=0.6)
    hint = f"did you mean {close[0]!r}?" if close else f"known: {', '.join(known)}"
    return ConfigError(_format_loc(loc[:-1]), f"unknown key {key!r} ({hint})")


def _first_problem(
    error: ValidationError, prefix: Sequence[int | str] = (), model: type[BaseModel] | None = None
) -> ConfigError:
    """The first validation error as one line; a refused scalar is shown (``got True``).
    Given the ``model`` validated, an unknown key comes first (it often explains a missing
    one: ``system:`` for ``systems:``), named with the closest known key."""
    problems = error.errors()
    if model is not None:
        for problem in problems:
            known = _model_fields_at(model, problem["loc"][:-1])
            if problem["type"] == "extra_forbidden" and known:
                return _unknown_key((*prefix, *problem["loc"]), known)
    first = problems[0]
    message = first["msg"]
    if isinstance(first.get("input"), bool | int | float | str):
        message += f" (got {first['input']!r})"
    return ConfigError(_format_loc((*prefix, *first["loc"])), message)


def _deep_merge(base: dict[str, Any], override: Mapping[str, Any]) -> dict[str, Any]:
    """``override`` over ``base``, recursively for mappings present in both, unless they
    name different ``kind``s (``skills: {kind: ppo}`` over SAC defaults starts afresh)."""
    merged = dict(base)
    for key, value in override.items():
        default = merged.get(key)
        if (
            isinstance(value, Mapping)
            and isinstance(default, dict)
            and value.get("kind", default.get("kind")) == default.get("kind")
        ):
            merged[key] = _deep_merge(merged[key], value)
        else:
            merged[key] = value
    return merged
