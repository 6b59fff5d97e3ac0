"""System names as configs spell them -> agent classes."""

from __future__ import annotations

from .base import Agent
from .baselines import OracleAgent, RandomAgent

SYSTEMS: dict[str, type[Agent]] = {
    "random": RandomAgent,
    "oracle": OracleAgent,
}
