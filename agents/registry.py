"""System names as configs spell them -> agent classes.

Each built-in is a ``"module:Class"`` target, imported only when a config names it, so that a
command that runs ``random`` and ``oracle`` never imports torch or Stable-Baselines3.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .base import Agent

_PACKAGE = __name__.rpartition(".")[0]  # hgrail_bench.agents

#: every built-in system: name -> ``"module:Class"`` (the module relative to this package)
TARGETS: dict[str, str] = {
    "random": "baselines:RandomAgent",
    "oracle": "baselines:OracleAgent",
    "hgrail": "hgrail:HGrail",
    "mgrail": "mgrail:MGrail",
    "mgrail_chain": "mgrail:MGrailGreedyChain",
    "bandit_mdb": "bandit_mdb:BanditMDB",
    "flat_ppo": "sb3:FlatPPO",
    "flat_sac": "sb3:FlatSAC",
    "hgrail_sac": "grail_sb3:HGrailSB3",
    "mgrail_sac": "grail_sb3:MGrailSB3",
    "mgrail_chain_sac": "grail_sb3:MGrailChainSB3",
    "bandit_mdb_sac": "grail_sb3:BanditMDBSB3",
    "hier_sb3": "hier_sb3:HierSB3",
    # TorchRL skills, seeds trained as a batch (the torchrl extra)
    "hgrail_torchrl": "grail_torchrl:HGrailTorchRL",
    # the given-skills track: scripted skills (scripted_skills.py)
    "infer_scripted": "scripted_skills:InferredPreconditions",
    "infer_explore_scripted": "scripted_skills:ExploringInferredPreconditions",
    "hgrail_scripted": "scripted_skills:HGrailScripted",
    "mgrail_scripted": "scripted_skills:MGrailScripted",
    "random_scripted": "scripted_skills:RandomScripted",
}


def target(name: str) -> str:
    """The import path ``package.module:Class`` of built-in ``name`` (nothing imported).

    :raises KeyError: ``name`` is not a built-in.
    """
    return f"{_PACKAGE}.{TARGETS[name]}"


def load(name: str) -> type[Agent]:
    """The class of built-in ``name``, importing its module (and only it) on first use.

    :raises KeyError: ``name`` is not a built-in.
    """
    module_name, _, class_name = target(name).partition(":")
    cls: type[Agent] = getattr(importlib.import_module(module_name), class_name)
    return cls


class _LazySystems(Mapping[str, "type[Agent]"]):
    """Name -> class over :data:`TARGETS`: listing names and ``in`` import nothing, reading
    a name imports that system's module."""

    def __getitem__(self, name: str) -> type[Agent]:
        return load(name)

    def __iter__(self) -> Iterator[str]:
        return iter(TARGETS)

    def __len__(self) -> int:
        return len(TARGETS)

    def __contains__(self, name: object) -> bool:
        return name in TARGETS


SYSTEMS: Mapping[str, type[Agent]] = _LazySystems()
