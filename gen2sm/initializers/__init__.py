"""Initializers: proposals of the query's viewpoint before (or instead of) the search.

``base.py`` (the :class:`Initializer` interface, :class:`Proposal`, :class:`InitializerRefused`) and
one file per implementation: ``essential.py`` (feature matches + an essential matrix, no weights),
``vggt.py`` (an adapter for a locally installed VGGT). :class:`gen2sm.eval.baseline.InitializerEstimator`
runs an initializer alone as the estimator (``gen2sm eval --method``).
"""

from gen2sm.initializers.base import Initializer, InitializerRefused, Proposal, proposal_from_rotation, unwarped_rotation
from gen2sm.initializers.essential import EssentialInitializer
from gen2sm.initializers.vggt import VGGTInitializer

__all__ = ["Initializer", "InitializerRefused", "Proposal", "EssentialInitializer", "VGGTInitializer", "proposal_from_rotation",
           "unwarped_rotation"]
