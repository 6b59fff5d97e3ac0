"""System names as configs spell them -> agent classes."""

from __future__ import annotations

from .bandit_mdb import BanditMDB
from .base import Agent
from .baselines import OracleAgent, RandomAgent
from .hgrail import HGrail
from .mgrail import MGrail, MGrailGreedyChain
from .sb3 import FlatPPO, FlatSAC

SYSTEMS: dict[str, type[Agent]] = {
    "random": RandomAgent,
    "oracle": OracleAgent,
    "hgrail": HGrail,
    "mgrail": MGrail,
    "mgrail_chain": MGrailGreedyChain,
    "bandit_mdb": BanditMDB,
    "flat_ppo": FlatPPO,
    "flat_sac": FlatSAC,
}
