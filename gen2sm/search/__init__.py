"""Search strategies over candidate viewpoints: grid (official/paper), CMA-ES, SGD, chains."""

from gen2sm.search.base import Bounds, Candidate, Evaluation, SearchObjective, SearchResult, SearchStrategy
from gen2sm.search.chain import Chain
from gen2sm.search.cma import CMASearch
from gen2sm.search.grid import GridSearch
from gen2sm.search.sgd import SGDRefine

__all__ = ["Bounds", "Candidate", "Evaluation", "SearchObjective", "SearchResult", "SearchStrategy", "Chain", "CMASearch", "GridSearch", "SGDRefine"]
