"""Indicators against a reference front: hand-computed values and pymoo's IGD+."""

import numpy as np
import pytest
from pymoo.indicators.igd_plus import IGDPlus

from snakemj.params import ParameterError
from snakemj.study.indicators import (
    ReferenceScorer,
    epsilon_multiplicative,
    gd_plus,
    igd_plus,
    point_floor,
    reference_power,
    window_of,
)

# Two reference points and a front, [P W, v m/s]; the values below are worked by hand in
# (P, -v): z1 = (1, -1), z2 = (2, -2); a1 = (1.5, -1), a2 = (2, -1.5).
Z = np.array([[1.0, 1.0], [2.0, 2.0]])
A = np.array([[1.5, 1.0], [2.0, 1.5]])


def test_igd_plus_hand_computed():
    # z1: a1 is worse by (0.5, 0) -> 0.5, a2 by (1, 0) -> 1; z2: a1 by (0, 1) -> 1, a2 by
    # (0, 0.5) -> 0.5. IGD+ = mean(0.5, 0.5) = 0.5.
    assert igd_plus(A, Z, np.ones(2)) == pytest.approx(0.5, abs=1e-15)
    # Scaling the power axis by 2 halves the power deficits only: z1 -> 0.25, z2 -> 0.5.
    assert igd_plus(A, Z, np.array([2.0, 1.0])) == pytest.approx(0.375, abs=1e-15)


def test_igd_plus_agrees_with_pymoo():
    rng = np.random.default_rng(3)
    front, ref = rng.random((15, 2)) + 0.1, rng.random((40, 2)) + 0.1
    flip = np.array([1.0, -1.0])
    expected = IGDPlus(ref * flip)(front * flip)
    assert igd_plus(front, ref, np.ones(2)) == pytest.approx(expected, rel=1e-12)


def test_epsilon_hand_computed():
    # z1 (P 1, v 1): a1 needs max(1.5/1, 1/1) = 1.5, a2 max(2, 1/1.5) = 2 -> 1.5;
    # z2 (P 2, v 2): a1 max(0.75, 2) = 2, a2 max(1, 2/1.5) = 4/3 -> 4/3. eps = 1.5.
    assert epsilon_multiplicative(A, Z) == pytest.approx(1.5, abs=1e-15)
    # A front twice as cheap and as fast as the reference beats it by a factor 2.
    assert epsilon_multiplicative(Z * [0.5, 1.0], Z) == pytest.approx(1.0, abs=1e-15)
    assert epsilon_multiplicative(Z * [0.5, 2.0], Z) == pytest.approx(0.5, abs=1e-15)


def _power_law(v):
    return np.column_stack([3.0 * v**2, v])


def test_loglog_interpolation_is_exact_on_a_power_law():
    ref = _power_law(np.linspace(0.2, 7.0, 9))
    v = np.linspace(0.2, 7.0, 200)
    assert np.allclose(reference_power(ref, v), 3.0 * v**2, rtol=1e-12)
    assert np.isnan(reference_power(ref, np.array([0.1, 7.5]))).all()


def test_scorer_identities():
    ref = _power_law(np.linspace(0.1, 7.0, 80))
    scorer = ReferenceScorer(ref)
    same = scorer(ref)
    # A finite front leaves gaps between its points, which IGD+ counts (the speed deficit
    # to the next slower point): small, and shrinking as the points get denser.
    dense = scorer(_power_law(np.linspace(0.1, 7.0, 800)))
    assert 0.0 < dense.igd_plus < same.igd_plus < 0.01
    assert same.epsilon == pytest.approx(1.0, abs=1e-9)
    assert same.hv_ratio == pytest.approx(1.0, abs=0.01)  # the same gaps, in hypervolume
    assert dense.hv_ratio == pytest.approx(1.0, abs=0.01)
    assert same.excess_median_pct == pytest.approx(0.0, abs=1e-9)
    assert same.share_below == 0.0 and same.share_above == 0.0
    worse = scorer(ref * [1.05, 1.0])  # 5 % more power everywhere
    assert worse.excess_median_pct == pytest.approx(5.0, rel=1e-9)
    assert worse.share_above == 1.0 and worse.epsilon == pytest.approx(1.05, rel=1e-6)
    assert worse.hv_ratio < 1.0 < scorer(ref * [0.95, 1.0]).hv_ratio
    better = scorer(ref * [0.95, 1.0])
    # Cheaper at every speed: below the reference, weakly dominating it (epsilon 1); only
    # cheaper *and* faster gets epsilon below 1.
    assert better.share_below == 1.0 and better.igd_plus < same.igd_plus
    assert better.epsilon == pytest.approx(1.0, abs=1e-12)
    assert scorer(ref * [0.95, 1.02]).epsilon == pytest.approx(1 / 1.02, rel=1e-9)


def test_window_and_errors():
    ref = _power_law(np.linspace(0.1, 7.0, 80))
    w = window_of(ref)
    assert w.v_lo == pytest.approx(0.35) and w.v_hi == pytest.approx(7.0)
    assert w.p_hi == pytest.approx(147.0)
    with pytest.raises(ParameterError, match="two points"):
        ReferenceScorer(np.array([[1.0, 1.0]]))
    with pytest.raises(ParameterError, match="low_fraction"):
        window_of(ref, low_fraction=1.0)


def _gd_plus_brute(front, ref, window, scale):
    """GD+ by a direct minimisation over the reference curve (bounded scalar search per
    point, started at its own speed), an implementation independent of the sampled one."""
    from scipy.optimize import minimize_scalar

    out = []
    for p, v in front:
        if v < window.v_lo:
            continue
        if v > window.v_hi:
            out.append(0.0)
            continue

        def d(s, p=p, v=v):
            z = reference_power(ref, np.array([s]))[0]
            return np.hypot(max(p - z, 0.0) / scale[0], max(s - v, 0.0) / scale[1])

        best = minimize_scalar(d, bounds=(v, window.v_hi), method="bounded",
                               options={"xatol": 1e-10})
        out.append(min(d(v), best.fun))
    return float(np.mean(out))


def test_gd_plus_against_a_direct_minimisation():
    ref = _power_law(np.linspace(0.1, 7.0, 80))
    scorer = ReferenceScorer(ref)
    rng = np.random.default_rng(5)
    v = np.sort(rng.uniform(0.4, 6.9, 30))
    front = np.column_stack([3.0 * v**2 * rng.uniform(1.0, 1.3, v.size), v])
    expected = _gd_plus_brute(front, scorer.reference, scorer.window, scorer.scale)
    got = gd_plus(front, scorer.reference, scorer.window, scorer.scale)
    assert got == pytest.approx(expected, rel=2e-3)
    assert scorer(front).gd_plus == pytest.approx(got, rel=1e-12)


def test_gd_plus_measures_convergence_not_number_of_points():
    ref = _power_law(np.linspace(0.1, 7.0, 80))
    scorer = ReferenceScorer(ref)
    few = _power_law(np.array([1.0, 3.0, 5.0]))  # three points on the reference
    assert scorer(few).gd_plus == pytest.approx(0.0, abs=1e-12)
    assert scorer(few).igd_plus > 0.05  # IGD+ counts the gaps between them
    assert scorer(few * [0.9, 1.0]).gd_plus == 0.0  # below the reference: no deficit
    # 5 % more power: the deficit of each point is its power excess, or less by moving
    # along the curve to a faster point of the same power.
    worse = scorer(few * [1.05, 1.0]).gd_plus
    own = np.mean(0.05 * few[:, 0]) / scorer.scale[0]
    assert 0.0 < worse <= own


def test_point_floor_bounds_what_k_points_can_read():
    ref = _power_law(np.linspace(0.1, 7.0, 80))
    scorer = ReferenceScorer(ref)
    w = scorer.window
    floor48 = point_floor(scorer, 48)
    even = _power_law(np.linspace(w.v_lo, w.v_hi, 48))
    assert 0.0 < floor48["igd_plus"] <= scorer(even).igd_plus
    assert floor48["hv_ratio"] >= scorer(even).hv_ratio - 1e-9
    assert floor48["gd_plus"] == 0.0 and floor48["excess_median_pct"] == 0.0
    floor200 = point_floor(scorer, 200)  # more points than IGD+ samples: they sit on them
    assert floor200["igd_plus"] == 0.0
    # The reference's own hypervolume is that of its finite samples and points, so points
    # spread along the curve between them can read slightly above 1.
    assert floor48["hv_ratio"] < floor200["hv_ratio"] <= 1.01
    with pytest.raises(ParameterError):
        point_floor(scorer, 0)
