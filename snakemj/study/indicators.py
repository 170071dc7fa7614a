"""Indicators of a power-speed front against a converged reference front.

The report's MSE, DI and S (eqs. 27-29, :mod:`snakemj.study.metrics`) are unsigned: a front
*better* than the one it is compared with counts as error. Against a reference that is
converged (:mod:`snakemj.study.reference`), these signed or dominance-compliant indicators say
how far a front is from the best attainable one:

* **IGD+** (Ishibuchi et al. 2015): the mean, over reference points z, of the distance to
  the nearest front point a counting only the objectives in which a is worse than z,
  d+(z, a) = sqrt(sum_i max(a_i - z_i, 0)^2). Objectives are (P, -v), each divided by the
  reference's range over the window, so IGD+ is a fraction of that range; 0 means the
  front weakly dominates the reference.
* **Multiplicative epsilon** (Zitzler et al. 2003): the smallest factor eps such that every
  reference point is weakly dominated by some front point once that point's power is
  divided by eps and its speed multiplied by eps: max_z min_a max(P_a / P_z, v_z / v_a).
  1 means as good as the reference; below 1, better (the reference is then not converged).
* **Hypervolume ratio**: the front's hypervolume in (P, -v) over the reference's, with one
  reference point for both, (1.1 max P_ref, v_lo) over the window.
* **Power excess at matched speed**: P_a / P_ref(v_a) - 1 for every front point inside the
  window; its median and 95th percentile in %, and the shares of points below and above
  the reference by more than ``rtol``.

Between its points the reference is interpolated by PCHIP in (log v, log P)
(:func:`reference_power`): the front is close to a power law (P ~ v^2 at a fixed shape), on
which that interpolation is exact, whereas PCHIP in (v, P) would be off by about
(dv / v)^2 / 4 between points dv apart, percent-level where the points are sparse relative
to v.

The **window** is the speed range [v_lo, v_top] with v_top the reference's top speed and
v_lo = ``low_fraction`` v_top: near v = 0 power tends to zero and every ratio to it is
noise. IGD+ uses the reference resampled at ``n_samples`` evenly spaced speeds of the window,
so that the density of the reference's own points (dense at low speed, where the grid's
front has most of its nodes) does not weight them; a finite front then scores slightly
above 0 for the gaps between its points. Epsilon, a maximum over reference points, uses the
reference's own points inside the window, so the reference scores exactly 1.
Fronts are arrays of shape (M, 2): column 0 power P in W, column 1 speed v in m/s.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.optimize import minimize

from snakemj.params import ParameterError
from snakemj.study.metrics import _check_front, hypervolume
from snakemj.study.pareto import front_from

LOW_FRACTION = 0.05  # v_lo / v_top of the window
N_SAMPLES = 101  # reference samples across the window for IGD+ and epsilon
EXCESS_RTOL = 1.0e-3  # a point counts as below or above the reference beyond 0.1 %
HV_MARGIN = 0.1  # the hypervolume reference power is (1 + margin) times the window's top
GD_SAMPLES = 2001  # reference samples across the window on which GD+ finds each nearest point


@dataclasses.dataclass(frozen=True)
class Window:
    """The speed range over which fronts are compared, and its power scale."""

    v_lo: float  # m/s
    v_hi: float  # m/s, the reference's top speed
    p_lo: float  # W, reference power at v_lo
    p_hi: float  # W, reference power at v_hi


def window_of(reference: np.ndarray, *, low_fraction: float = LOW_FRACTION) -> Window:
    """The comparison window of a reference front.

    Args:
        reference: Reference front (M, 2) [P W, v m/s], M >= 2 distinct positive speeds.
        low_fraction: v_lo as a fraction of the top speed, in [0, 1).

    Raises:
        ParameterError: on a malformed front or fraction.
    """
    ref = _reference(reference)
    if not 0.0 <= low_fraction < 1.0:
        raise ParameterError(f"low_fraction must be in [0, 1), got {low_fraction!r}")
    v_hi = float(ref[:, 1].max())
    v_lo = max(low_fraction * v_hi, float(ref[:, 1].min()))
    p_lo, p_hi = reference_power(ref, np.array([v_lo, v_hi]))
    return Window(v_lo=v_lo, v_hi=v_hi, p_lo=float(p_lo), p_hi=float(p_hi))


def _reference(reference: np.ndarray) -> np.ndarray:
    ref = _check_front("reference", reference)
    ref = front_from(*ref[(ref[:, 0] > 0) & (ref[:, 1] > 0)].T)
    # Speeds a few ulps apart can share a logarithm; the interpolation needs them distinct.
    log_v = np.log(ref[:, 1])
    ref = ref[np.concatenate([[True], np.diff(log_v) > 0])]
    if len(ref) < 2:
        raise ParameterError("reference needs at least two points with positive power and speed")
    return ref


def reference_power(reference: np.ndarray, speed: np.ndarray) -> np.ndarray:
    """Reference power at given speeds, W: PCHIP in (log v, log P); NaN outside its range.

    Args:
        reference: (M, 2) [P W, v m/s] with P > 0, v > 0 (see :func:`_reference`).
        speed: (N,) m/s.
    """
    ref = _reference(reference)
    v = np.asarray(speed, dtype=float)
    out = np.full(v.shape, np.nan)
    ok = (v >= ref[0, 1]) & (v <= ref[-1, 1])
    f = PchipInterpolator(np.log(ref[:, 1]), np.log(ref[:, 0]), extrapolate=False)
    out[ok] = np.exp(f(np.log(v[ok])))
    return out


def resample(reference: np.ndarray, window: Window, n: int = N_SAMPLES) -> np.ndarray:
    """The reference at ``n`` evenly spaced speeds of the window (PCHIP in power), (n, 2)."""
    v = np.linspace(window.v_lo, window.v_hi, n)
    return np.column_stack([reference_power(reference, v), v])


def igd_plus(front: np.ndarray, samples: np.ndarray, scale: np.ndarray) -> float:
    """IGD+ of a front to reference samples in (P, -v) divided by ``scale``.

    Args:
        front: (N, 2) [P W, v m/s].
        samples: (R, 2) reference points [P W, v m/s].
        scale: (2,) [W, m/s] dividing each objective.

    Returns:
        IGD+, dimensionless; inf for an empty front.
    """
    front = _check_front("front", front)
    if len(front) == 0:
        return float("inf")
    flip = np.array([1.0, -1.0]) / np.asarray(scale, dtype=float)
    a, z = front * flip, np.asarray(samples, dtype=float) * flip
    worse = np.maximum(a[None, :, :] - z[:, None, :], 0.0)  # (R, N, 2)
    return float(np.sqrt((worse**2).sum(axis=2)).min(axis=1).mean())


def gd_plus(front: np.ndarray, reference: np.ndarray, window: Window, scale: np.ndarray,
            n_samples: int = GD_SAMPLES) -> float:
    """GD+ of a front to the reference curve in (P, -v) divided by ``scale``.

    Each front point a = (P_a, v_a) inside the window is matched with the point z of the
    reference curve (PCHIP in (log v, log P), :func:`reference_power`) that minimises
    d+(z, a) = sqrt((max(P_a - P_z, 0) / s_P)^2 + (max(v_z - v_a, 0) / s_v)^2). A point on or
    below the curve scores 0 (z at its own speed); one above it is matched along the curve
    at its own speed and faster, sampled at ``n_samples`` speeds of the window. Points faster
    than the window's top score 0 (they beat the reference), slower ones are left out, as for
    the power excess.

    Args:
        front: (N, 2) [P W, v m/s].
        reference: (M, 2) reference front [P W, v m/s].
        window: The comparison window.
        scale: (2,) [W, m/s] dividing each objective.
        n_samples: Reference samples across the window.

    Returns:
        GD+, dimensionless; NaN when no front point lies inside the window or above it.
    """
    front = _check_front("front", front)
    a = front[front[:, 1] >= window.v_lo]
    if not len(a):
        return float("nan")
    inside = a[:, 1] <= window.v_hi
    d = np.zeros(len(a))
    P_own = reference_power(reference, a[inside, 1])
    above = np.flatnonzero(inside)[a[inside, 0] > P_own]
    if above.size:
        s_p, s_v = (float(x) for x in scale)
        curve = resample(reference, window, n_samples)
        for chunk in np.array_split(above, max(1, above.size // 256)):
            pa, va = a[chunk, 0][:, None], a[chunk, 1][:, None]
            dp = np.maximum(pa - curve[None, :, 0], 0.0) / s_p
            dv = (curve[None, :, 1] - va) / s_v
            dist = np.where(dv >= 0.0, np.hypot(dp, dv), np.inf).min(axis=1)
            own = (a[chunk, 0] - reference_power(reference, a[chunk, 1])) / s_p
            d[chunk] = np.minimum(dist, own)
    return float(d.mean())


def epsilon_multiplicative(front: np.ndarray, samples: np.ndarray) -> float:
    """Multiplicative epsilon of a front to reference samples (powers and speeds > 0).

    Returns:
        max_z min_a max(P_a / P_z, v_z / v_a), dimensionless; inf for an empty front.
    """
    front = _check_front("front", front)
    front = front[(front[:, 0] > 0) & (front[:, 1] > 0)]
    if len(front) == 0:
        return float("inf")
    z = np.asarray(samples, dtype=float)
    ratio = np.maximum(front[None, :, 0] / z[:, None, 0], z[:, None, 1] / front[None, :, 1])
    return float(ratio.min(axis=1).max())


def hv_ref_point(window: Window, *, margin: float = HV_MARGIN) -> np.ndarray:
    """(P W, v m/s) reference point of the hypervolumes over a window."""
    return np.array([(1.0 + margin) * window.p_hi, window.v_lo])


def _hv(front: np.ndarray, ref_point: np.ndarray) -> float:
    flip = np.array([1.0, -1.0])
    keep = (front[:, 0] < ref_point[0]) & (front[:, 1] > ref_point[1])
    return hypervolume(front[keep] * flip, ref_point * flip)


def power_excess(front: np.ndarray, reference: np.ndarray, window: Window) -> np.ndarray:
    """P / P_ref(v) - 1 for the front's points inside the window, shape (K,)."""
    front = _check_front("front", front)
    inside = front[(front[:, 1] >= window.v_lo) & (front[:, 1] <= window.v_hi)]
    return inside[:, 0] / reference_power(reference, inside[:, 1]) - 1.0


@dataclasses.dataclass(frozen=True)
class ReferenceMetrics:
    """A front scored against a reference front over the window (see the module docstring)."""

    igd_plus: float  # dimensionless (fraction of the reference's range)
    gd_plus: float  # dimensionless, the same units; NaN without a point inside the window
    epsilon: float  # dimensionless, >= 1 unless the front beats the reference
    hv_ratio: float  # front's hypervolume over the reference's
    excess_median_pct: float  # %, median power excess at matched speed (NaN: no point inside)
    excess_p95_pct: float  # %, its 95th percentile
    share_below: float  # fraction of the points inside more than EXCESS_RTOL below
    share_above: float  # fraction more than EXCESS_RTOL above
    n_inside: int  # front points inside the window
    top_speed_ratio: float  # the front's top speed over the reference's


class ReferenceScorer:
    """Scores fronts against one reference front (window, samples and scales computed once).

    Args:
        reference: (M, 2) reference front [P W, v m/s]; points with P <= 0 or v <= 0 are
            left out.
        window: The comparison window (default: :func:`window_of` the reference).
        rtol: Relative band around the reference counted as neither below nor above.

    Raises:
        ParameterError: on a malformed reference.
    """

    def __init__(self, reference: np.ndarray, *, window: Window | None = None,
                 rtol: float = EXCESS_RTOL) -> None:
        self.reference = _reference(reference)
        self.window = window_of(self.reference) if window is None else window
        self.rtol = float(rtol)
        w = self.window
        self.samples = resample(self.reference, w)
        self.scale = np.array([max(w.p_hi - w.p_lo, 1e-12), w.v_hi - w.v_lo])
        self.hv_point = hv_ref_point(w)
        inside = (self.reference[:, 1] >= w.v_lo) & (self.reference[:, 1] <= w.v_hi)
        self.points = self.reference[inside]
        self.hv_reference = _hv(np.vstack([self.samples, self.points]), self.hv_point)

    def __call__(self, front: np.ndarray) -> ReferenceMetrics:
        """The indicators of ``front`` ((N, 2) [P W, v m/s], failed gaits removed)."""
        front = _check_front("front", front)
        excess = power_excess(front, self.reference, self.window)
        n = excess.size
        return ReferenceMetrics(
            igd_plus=igd_plus(front, self.samples, self.scale),
            gd_plus=gd_plus(front, self.reference, self.window, self.scale),
            epsilon=epsilon_multiplicative(front, self.points),
            hv_ratio=_hv(front, self.hv_point) / self.hv_reference,
            excess_median_pct=float(100 * np.median(excess)) if n else float("nan"),
            excess_p95_pct=float(100 * np.percentile(excess, 95)) if n else float("nan"),
            share_below=float(np.mean(excess < -self.rtol)) if n else float("nan"),
            share_above=float(np.mean(excess > self.rtol)) if n else float("nan"),
            n_inside=int(n),
            top_speed_ratio=float(front[:, 1].max() / self.window.v_hi) if len(front) else 0.0,
        )


def _front_hv(front: np.ndarray, ref_point: np.ndarray) -> float:
    """Hypervolume in (P, -v) of points sorted by speed along a monotone front (fast path)."""
    P = np.minimum(front[:, 0], ref_point[0])
    v = np.maximum(front[:, 1], ref_point[1])
    steps = np.diff(np.concatenate([[ref_point[1]], v]))
    return float(np.sum((ref_point[0] - P) * np.maximum(steps, 0.0)))


def _even_arc(dense: np.ndarray, scale: np.ndarray, k: int) -> np.ndarray:
    """``k`` speeds spaced evenly along a curve's arc length in the scaled objectives."""
    scaled = dense / scale
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(scaled, axis=0).T))])
    return np.interp(np.linspace(0.0, arc[-1], k), arc, dense[:, 1])


def point_floor(scorer: ReferenceScorer, k: int) -> dict[str, float]:
    """The best each indicator can read for a front of ``k`` points, all on the reference.

    IGD+ and the hypervolume reward the number of points: ``k`` points on the reference
    leave gaps that IGD+ counts against its samples and the hypervolume misses. Their
    floors are found by placing the ``k`` points on the reference and optimising their
    speeds by L-BFGS-B (from an even spread in speed for IGD+, along the arc length in the
    scaled objectives for the hypervolume). A front of ``k`` points can reach the values
    returned; the optimiser stops at a local optimum of a non-smooth function, so the best
    placement may read slightly better (a few per cent of the floor). With ``k`` at or
    above the number of IGD+ samples the points sit on the samples and IGD+ is 0. GD+ and the power excess measure convergence alone: any points on the reference
    read 0.

    Args:
        scorer: The reference and its window.
        k: Number of front points, >= 1.

    Returns:
        ``{"igd_plus", "gd_plus", "excess_median_pct", "hv_ratio"}``: the lowest IGD+, GD+
        and excess and the highest hypervolume ratio found for ``k`` points.

    Raises:
        ParameterError: if ``k`` is not a positive integer.
    """
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
        raise ParameterError(f"k must be a positive integer, got {k!r}")
    w = scorer.window
    dense = resample(scorer.reference, w, 20001)  # the curve the points are placed on

    def on_curve(v: np.ndarray) -> np.ndarray:
        v = np.sort(np.clip(v, w.v_lo, w.v_hi))
        return np.column_stack([np.interp(v, dense[:, 1], dense[:, 0]), v])

    def igd(v: np.ndarray) -> float:
        return igd_plus(on_curve(v), scorer.samples, scorer.scale)

    def hv(v: np.ndarray) -> float:
        return -_front_hv(on_curve(v), scorer.hv_point) / scorer.hv_reference

    # IGD+'s samples are even in speed, the hypervolume weighs the arc: each starts there.
    starts = {"igd_plus": np.linspace(w.v_lo, w.v_hi, k),
              "hv_ratio": _even_arc(dense, scorer.scale, k)}
    best = {}
    for name, f in (("igd_plus", igd), ("hv_ratio", hv)):
        if name == "igd_plus" and k >= len(scorer.samples):
            best[name] = 0.0
            continue
        res = minimize(f, starts[name], method="L-BFGS-B", bounds=[(w.v_lo, w.v_hi)] * k,
                       options={"maxiter": 100, "eps": 1e-6 * (w.v_hi - w.v_lo)})
        best[name] = min(f(starts[name]), float(res.fun))
    return {"igd_plus": float(best["igd_plus"]), "gd_plus": 0.0, "excess_median_pct": 0.0,
            "hv_ratio": float(-best["hv_ratio"])}
