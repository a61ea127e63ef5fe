"""
sb3-contrib's ARS with its candidates evaluated side by side on one vector env (a peer of the comparisons). Needs
``sb3-contrib`` (the ``zoo`` extra); not imported by :mod:`sb3_po2pe` itself.
"""

from sb3_po2pe.vector_ars.vector_ars import CandidateEpisodes, VectorARS

__all__ = ["CandidateEpisodes", "VectorARS"]
