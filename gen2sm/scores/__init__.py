"""Scores: how well a candidate query viewpoint explains the images (lower loss is better)."""

from gen2sm.scores.base import DenoiserObjective, DenoisingScore, Objective, ReferenceState, RowBlock, Score
from gen2sm.scores.generate_match import GenerateMatchScore
from gen2sm.scores.one_side import OneSideScore
from gen2sm.scores.two_side import TwoSideScore

__all__ = ["DenoiserObjective", "DenoisingScore", "Objective", "ReferenceState", "RowBlock", "Score", "OneSideScore", "TwoSideScore", "GenerateMatchScore"]
