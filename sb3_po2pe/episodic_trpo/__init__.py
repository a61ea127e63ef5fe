"""
sb3-contrib's TRPO on batches of exactly n complete episodes (the thesis's TRPO baseline). Needs ``sb3-contrib``
(the ``zoo`` extra); not imported by :mod:`sb3_po2pe` itself.
"""

from sb3_po2pe.episodic_trpo.advantages import episodic_advantages
from sb3_po2pe.episodic_trpo.episodic_trpo import EpisodicTRPO

__all__ = ["EpisodicTRPO", "episodic_advantages"]
