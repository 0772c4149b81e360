"""SGD refinement: the official step, learning-rate schedule and term alternation."""

import pytest
import torch
from _toy import Quadratic

from gen2sm.search import Candidate, SGDRefine


def test_steps_follow_the_official_schedule_exactly():
    a, b, c = 1e-4, 2e-4, 0.5
    f = Quadratic(e0=40.0, a0=100.0, d0=0.1, a=a, b=b, c=c, n_terms=4)
    res = SGDRefine(iterations=4).run(f, Candidate(45.0, 95.0))
    el, az, dr = 45.0, 95.0, 0.0
    lrs = [1400.0, 1400.0, 700.0, 700.0]
    for k, lr in enumerate(lrs):
        frac = 0.5  # interval 2: each step uses half of the terms
        assert res.trace[k].elevation == pytest.approx(el) and res.trace[k].azimuth == pytest.approx(az)
        assert res.trace[k].loss == pytest.approx(frac * (a * (el - 40) ** 2 + b * (az - 100) ** 2 + c * (dr - 0.1) ** 2))
        el, az, dr = (
            el - lr * frac * 2 * a * (el - 40),
            az - lr * frac * 2 * b * (az - 100),
            dr - (lr / 1400.0) * frac * 2 * c * (dr - 0.1),
        )
    assert (res.elevation, res.azimuth, res.d_radius) == (pytest.approx(el), pytest.approx(az), pytest.approx(dr))
    # terms alternate even / odd
    assert [call["terms"] for call in f.calls] == [slice(k % 2, None, 2) for k in range(4)]
    assert res.rows == f.rows and [e.stage for e in res.trace] == [f"sgd:{k}" for k in range(4)]


def test_interval_one_and_few_terms_use_all_terms():
    f = Quadratic(n_terms=1)
    SGDRefine(iterations=2, interval=2).run(f, Candidate(10.0, 10.0))
    assert [c["terms"] for c in f.calls] == [None, None]
    f = Quadratic(n_terms=4)
    SGDRefine(iterations=2, interval=1).run(f, Candidate(10.0, 10.0))
    assert [c["terms"] for c in f.calls] == [slice(0, None, 1)] * 2


def test_max_step_caps_each_angle():
    f = Quadratic(e0=0.0, a0=0.0, a=1.0, b=1.0)
    res = SGDRefine(iterations=1, max_step=2.0).run(f, Candidate(30.0, 30.0))
    assert res.elevation == pytest.approx(28.0) and res.azimuth == pytest.approx(28.0)


def test_zero_iterations_evaluates_the_start():
    f = Quadratic()
    res = SGDRefine(iterations=0).run(f, Candidate(10.0, 20.0))
    assert (res.elevation, res.azimuth) == (10.0, 20.0) and len(res.trace) == 1


def test_unknown_start_and_bad_settings():
    with pytest.raises(ValueError, match="initial elevation"):
        SGDRefine().run(Quadratic(), Candidate(None))
    with pytest.raises(ValueError):
        SGDRefine(iterations=-1)
    with pytest.raises(ValueError):
        SGDRefine(lr=-1.0)
    with pytest.raises(ValueError):
        SGDRefine(max_step=0.0)


def test_refine_stage_is_requested():
    class Staged(Quadratic):
        def stage(self, purpose):
            self.purpose = purpose
            return self

    f = Staged()
    SGDRefine(iterations=1).run(f, Candidate(1.0))
    assert f.purpose == "refine"
    assert torch.is_grad_enabled()
