"""Search strategies over candidate viewpoints: grid (official/paper), successive halving with view pruning, CMA-ES, SGD, trust-region refinement, chains, the query's in-plane roll."""

from gen2sm.search.base import Bounds, Candidate, Evaluation, SearchObjective, SearchResult, SearchStrategy
from gen2sm.search.chain import Chain
from gen2sm.search.cma import CMASearch
from gen2sm.search.grid import GridSearch
from gen2sm.search.halving import HalvingGridSearch
from gen2sm.search.roll import RollResult, RollSearch
from gen2sm.search.sgd import SGDRefine
from gen2sm.search.trust_region import TrustRegionRefine

__all__ = ["Bounds", "Candidate", "Evaluation", "SearchObjective", "SearchResult", "SearchStrategy", "Chain", "CMASearch", "GridSearch", "HalvingGridSearch", "SGDRefine", "TrustRegionRefine", "RollSearch", "RollResult"]
