"""Chains: results feed the next strategy; traces and rows add up; stages by purpose."""

import pytest
from _toy import Quadratic

from gen2sm.search import Candidate, Chain, GridSearch, SGDRefine


class Staged(Quadratic):
    def __init__(self, **kw):
        super().__init__(**kw)
        self.refine = Quadratic(**kw)
        self.asked = []

    def stage(self, purpose):
        self.asked.append(purpose)
        return self if purpose == "search" else self.refine


def test_grid_then_sgd():
    f = Staged(e0=47.0, a0=100.0, a=5e-4, b=5e-4)
    res = Chain({"grid": GridSearch(), "sgd": SGDRefine(iterations=3)}).run(f, Candidate(30.0))
    assert f.asked == ["search", "refine"]
    grid_trace = [e for e in res.trace if e.stage.startswith("grid")]
    sgd_trace = [e for e in res.trace if e.stage.startswith("sgd")]
    assert len(grid_trace) == 34 and len(sgd_trace) == 3
    # sgd starts where the grid ended
    assert (sgd_trace[0].elevation, sgd_trace[0].azimuth) == (45.0, 100.0)
    assert res.rows == f.rows + f.refine.rows
    assert res.elevation == pytest.approx(47.0, abs=1.0)


def test_bad_chains():
    with pytest.raises(ValueError, match="at least one"):
        Chain([])
    with pytest.raises(ValueError, match="SearchStrategy"):
        Chain([object()])
