"""Shared fixtures: tiny configs that run in a second or two."""

from __future__ import annotations

import copy
from typing import Any

import pytest

from hgrail_bench.harness.config import RunConfig, parse_config

TINY: dict[str, Any] = {
    "name": "tiny",
    "seeds": 2,
    "protocol": {"epochs": 6, "eval_every": 2, "checkpoint_every": 1},
    "metrics": {"bootstrap": 200},
    "systems": {"random": {}, "oracle": {}},
}


@pytest.fixture
def tiny_data() -> dict[str, Any]:
    return copy.deepcopy(TINY)


@pytest.fixture
def tiny_config(tiny_data: dict[str, Any]) -> RunConfig:
    return parse_config(tiny_data)
