"""Scores: how well a candidate query viewpoint explains the images (lower loss is better).

``base.py`` (the :class:`Score` and :class:`Objective` interfaces, :class:`BackboneScore`),
``state.py`` (:class:`ReferenceState`, :class:`IntermediateViews` and their on-disk format),
``denoising.py`` (the batched denoiser-residual engine), and one file per score: ``two_side.py``,
``one_side.py``, ``generate_match.py``.
"""

from gen2sm.scores.base import BackboneScore, Objective, Score
from gen2sm.scores.denoising import DenoiserObjective, DenoisingScore, RowBlock
from gen2sm.scores.generate_match import GenerateMatchScore
from gen2sm.scores.one_side import OneSideScore
from gen2sm.scores.state import IntermediateViews, ReferenceState
from gen2sm.scores.two_side import TwoSideScore

__all__ = [
    "BackboneScore", "DenoiserObjective", "DenoisingScore", "IntermediateViews", "Objective", "ReferenceState",
    "RowBlock", "Score", "OneSideScore", "TwoSideScore", "GenerateMatchScore",
]
