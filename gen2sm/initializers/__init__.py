"""Initializers: proposals of the query's viewpoint before (or instead of) the search.

``base.py`` (the :class:`Initializer` interface, :class:`Proposal`, :class:`InitializerRefused`) and
one file per implementation: ``essential.py`` (feature matches + an essential matrix, no weights).
"""

from gen2sm.initializers.base import Initializer, InitializerRefused, Proposal
from gen2sm.initializers.essential import EssentialInitializer

__all__ = ["Initializer", "InitializerRefused", "Proposal", "EssentialInitializer"]
