"""System names as configs spell them -> agent classes."""

from __future__ import annotations

from .bandit_mdb import BanditMDB
from .base import Agent
from .baselines import OracleAgent, RandomAgent
from .grail_sb3 import BanditMDBSB3, HGrailSB3, MGrailChainSB3, MGrailSB3
from .hgrail import HGrail
from .hier_sb3 import HierSB3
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
    "hgrail_sac": HGrailSB3,
    "mgrail_sac": MGrailSB3,
    "mgrail_chain_sac": MGrailChainSB3,
    "bandit_mdb_sac": BanditMDBSB3,
    "hier_sb3": HierSB3,
}
