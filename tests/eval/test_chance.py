"""Random-azimuth baseline, p-values and histograms of benchmark results (gen2sm.eval.synthetic)."""

import math

import pytest

from gen2sm.data.pairs import SyntheticPair
from gen2sm.eval.synthetic import PairResult, chance_baseline, error_histogram, viewpoint_change


def _result(ref, query, error, az_error=0.0):
    return PairResult(SyntheticPair("x", ref, query), query[0], query[1], error, 0.0, az_error, 10, 1.0)


def test_chance_of_a_random_azimuth_at_the_equator_is_the_arc_fraction():
    # both cameras on the equator: the rotation error of a wrong azimuth is the azimuth error itself
    r = _result((0.0, 0.0, 1.8), (0.0, 90.0, 1.8), 1.0)
    chance, p = chance_baseline([r], threshold=30.0)
    assert chance == pytest.approx(60.0 / 360.0, abs=2 / 720)
    assert p == pytest.approx(chance)  # one success: P(chance success)


def test_p_value_is_poisson_binomial():
    rs = [_result((0.0, 0.0, 1.8), (0.0, 90.0, 1.8), e) for e in (1.0, 1.0, 50.0)]
    chance, p = chance_baseline(rs, threshold=30.0)
    q = chance
    assert p == pytest.approx(3 * q * q * (1 - q) + q ** 3, rel=1e-6)  # P(at least 2 of 3)
    _, p_none = chance_baseline([_result((0.0, 0.0, 1.8), (0.0, 90.0, 1.8), 90.0)])
    assert p_none == pytest.approx(1.0)
    with pytest.raises(ValueError):
        chance_baseline([])


def test_histogram_and_viewpoint_change():
    rs = [_result((0.0, 0.0, 1.8), (0.0, 90.0, 1.8), 1.0, e) for e in (-179.0, -1.0, 1.0, 179.0, 181.0)]
    h = error_histogram(rs, bins=4)
    assert h == [2, 1, 1, 1]  # 181 wraps to -179
    assert viewpoint_change(SyntheticPair("x", (0.0, 0.0, 1.8), (0.0, 120.0, 1.8))) == pytest.approx(120.0)
    assert viewpoint_change(SyntheticPair("x", (0.0, 10.0, 1.8), (90.0, 10.0, 1.8))) == pytest.approx(90.0)
    assert math.isclose(viewpoint_change(SyntheticPair("x", (20.0, 5.0, 1.8), (20.0, 5.0, 1.8))), 0.0, abs_tol=1e-5)
