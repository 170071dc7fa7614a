"""Gait families: parameter vectors mapped to periodic joint references.

A :class:`GaitFamily` names its parameters (with units and bounds) and maps a (B, P)
array of them to *waveforms*, the form every backend simulates (:func:`waveforms`). The
serpenoid's waveform is its own (alpha, beta, omega) row, so that serpenoid results are
the ones computed by :func:`snakemj.physics.gait.joint_reference` from eq. 20 bit for bit.
Every other family's waveform is a finite Fourier series with one frequency omega,

    phi_j(t) = sum_{k=1..K} s_kj sin(k omega t) + c_kj cos(k omega t),   j = 0..n-2,

stored as the row ``(A, 0, omega, s_1., c_1., s_2., c_2., ...)``: columns 0 and 2 keep the
serpenoid's meaning of an amplitude scale (A = max_j sum_k |(s_kj, c_kj)|, an upper bound
of |phi_j|, rad) and omega (rad/s), which is all the step plans and tolerances read; column
1 is zero. Its width 3 + 2 K (n-1) is never 3, so the two forms cannot be confused.

The families (each contains the serpenoid: :meth:`GaitFamily.from_serpenoid`):

* ``serpenoid``: phi_j = alpha sin(omega t + j beta) (eq. 20).
* ``taper``: phi_j = alpha (1 + tau (2 j / (n-2) - 1)) sin(omega t + j beta), a linear
  amplitude envelope from head (j = 0) to tail (j = n-2); mean amplitude alpha.
* ``harmonic``: the serpenoid plus a travelling 3rd harmonic, + s3 sin(3 (omega t +
  j beta)) + c3 cos(3 (omega t + j beta)); ``harmonic2`` adds a 2nd harmonic s2 sin(2
  (omega t + j beta)) + c2 cos(2 (omega t + j beta)). An added harmonic's two coefficients
  (its amplitude hypot(s, c) and phase atan2(c, s)) are Cartesian so that the serpenoid,
  where they vanish, is inside the box: in amplitude and phase it would be on a bound,
  with every phase the same gait, and a search from it could not tell which way to go.
* ``fourier1`` .. ``fourier3``: each joint its own K = 1..3 harmonics (s_kj, c_kj), one omega.

A waveform without even harmonics is half-wave symmetric, phi(t + T/2) = -phi(t), as the
serpenoid is (:func:`half_wave_symmetric`); the engine measures such a gait over half a
cycle, and on the Coulomb ground solves the mirror map of a half cycle for its orbit.
``harmonic2``, ``fourier2`` and ``fourier3`` break it: their gaits are measured over whole
cycles, on the orbit of the map of a whole cycle (:func:`snakemj.engine.measure.measure_unit`).
"""

from __future__ import annotations

import dataclasses
import math
from functools import partial
from typing import Callable

import numpy as np

from snakemj.params import ParameterError, SearchSpace

SERPENOID_WIDTH = 3  # columns of a serpenoid waveform: (alpha rad, beta rad, omega rad/s)
HARMONIC_MAX_DEG = 45.0  # deg, the largest coefficient of an added harmonic (harmonic, harmonic2)
TAPER_MAX = 1.0  # |tau| at most: the head or the tail joint still at rest at the bound


@dataclasses.dataclass(frozen=True, eq=False)
class GaitFamily:
    """A family of periodic gaits: named parameters with bounds, and their waveforms.

    Attributes:
        name: the family's name (``serpenoid``, ``taper``, ``harmonic``, ...).
        names: the parameter names, in column order.
        units: each parameter's unit (``rad``, ``rad/s`` or ``1``).
        lower, upper: (P,) bounds of the parameters in those units.
        harmonics: the harmonics k its waveforms hold.
        build: (params (B, P), n_links) -> waveforms; see :func:`waveforms`.
        embed: serpenoid gaits (B, 3) -> this family's params (B, P), the same gaits.
    """

    name: str
    names: tuple[str, ...]
    units: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    harmonics: tuple[int, ...]
    build: Callable[[np.ndarray, int], np.ndarray]
    embed: Callable[[np.ndarray, int], np.ndarray]

    @property
    def n_var(self) -> int:
        """The number of parameters P."""
        return len(self.names)

    @property
    def symmetric(self) -> bool:
        """Whether every waveform is half-wave symmetric (no even harmonic)."""
        return all(k % 2 for k in self.harmonics)

    @property
    def columns(self) -> tuple[str, ...]:
        """Column names of the parameters in result tables: angles in degrees."""
        return tuple(f"{n}_deg" if u == "rad" else f"{n}_{u.replace('/', '_')}" if u != "1"
                     else n for n, u in zip(self.names, self.units))

    def check(self, params: np.ndarray) -> np.ndarray:
        """``params`` as a (B, P) float array.

        Raises:
            ParameterError: for the wrong width, values that are not finite, or omega <= 0.
        """
        arr = np.asarray(params, dtype=float)
        if arr.ndim == 1:
            arr = arr[None, :]
        if arr.ndim != 2 or arr.shape[1] != self.n_var:
            raise ParameterError(f"{self.name} gaits have {self.n_var} parameters "
                                 f"({', '.join(self.names)}), got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ParameterError("gait parameters must be finite")
        if np.any(arr[:, self.names.index("omega")] <= 0):
            raise ParameterError("omega must be > 0 for every gait")
        return arr

    def waveforms(self, params: np.ndarray, n_links: int) -> np.ndarray:
        """The waveforms (B, W) of the gaits ``params`` (B, P) on an ``n_links`` robot."""
        return self.build(self.check(params), int(n_links))

    def from_serpenoid(self, gaits: np.ndarray, n_links: int) -> np.ndarray:
        """This family's parameters (B, P) of the serpenoid gaits (B, 3) (alpha, beta, omega)."""
        return self.embed(np.atleast_2d(np.asarray(gaits, dtype=float)), int(n_links))

    def to_degrees(self, params: np.ndarray) -> np.ndarray:
        """``params`` with the angles in degrees (the units of :attr:`columns`)."""
        scale = np.array([180.0 / math.pi if u == "rad" else 1.0 for u in self.units])
        return np.asarray(params, dtype=float) * scale


def fourier_row(omega: np.ndarray, s: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Waveforms from Fourier coefficients: s, c (B, K, n-1) rad of harmonics 1..K, omega (B,)."""
    amplitude = np.hypot(s, c).sum(axis=1).max(axis=1)
    B, K, J = s.shape
    coeffs = np.stack([s, c], axis=2).reshape(B, 2 * K * J)  # s_1., c_1., s_2., c_2., ...
    return np.column_stack([amplitude, np.zeros(B), omega, coeffs])


def fourier_coefficients(waveforms: np.ndarray, n_links: int) -> tuple[np.ndarray, np.ndarray]:
    """s, c (B, K, n-1) of non-serpenoid waveforms (B, W), the inverse of :func:`fourier_row`.

    Raises:
        ParameterError: if W is not 3 + 2 K (n-1) for a whole K >= 1.
    """
    B, W = waveforms.shape
    J = n_links - 1
    if W <= SERPENOID_WIDTH or (W - SERPENOID_WIDTH) % (2 * J):
        raise ParameterError(f"a waveform of a {n_links}-link robot has 3 (serpenoid) or "
                             f"3 + 2 K (n-1) = 3 + {2 * J} K columns, got {W}")
    K = (W - SERPENOID_WIDTH) // (2 * J)
    block = waveforms[:, SERPENOID_WIDTH:].reshape(B, K, 2, J)
    return block[:, :, 0], block[:, :, 1]


def half_wave_symmetric(waveforms: np.ndarray, n_links: int) -> np.ndarray:
    """(B,) True where phi(t + T/2) = -phi(t): a serpenoid, or no even harmonic."""
    if waveforms.shape[1] == SERPENOID_WIDTH:
        return np.ones(len(waveforms), dtype=bool)
    s, c = fourier_coefficients(waveforms, n_links)
    even = np.abs(s[:, 1::2]).sum(axis=(1, 2)) + np.abs(c[:, 1::2]).sum(axis=(1, 2))
    return even == 0.0


def _serpenoid_coefficients(alpha: np.ndarray, beta: np.ndarray, n_links: int,
                            k: int = 1, phase: np.ndarray | float = 0.0) -> tuple:
    """s, c (B, n-1) of alpha_j sin(k (omega t + j beta) + phase); alpha (B,) or (B, n-1)."""
    j = np.arange(n_links - 1)
    phase = np.asarray(phase, dtype=float)
    shift = k * beta[:, None] * j + (phase[:, None] if phase.ndim else phase)
    a = alpha if np.ndim(alpha) == 2 else alpha[:, None]
    return a * np.cos(shift), a * np.sin(shift)


def _taper_envelope(tau: np.ndarray, n_links: int) -> np.ndarray:
    """(B, n-1) amplitude factors 1 + tau (2 j / (n-2) - 1) from head to tail (1 for one joint)."""
    j = np.arange(n_links - 1)
    ramp = 2.0 * j / (n_links - 2) - 1.0 if n_links > 2 else np.zeros(1)
    return 1.0 + tau[:, None] * ramp


def _serpenoid_build(p: np.ndarray, n_links: int) -> np.ndarray:
    return p.copy()


def _taper_build(p: np.ndarray, n_links: int) -> np.ndarray:
    alpha = p[:, 0:1] * _taper_envelope(p[:, 3], n_links)
    s, c = _serpenoid_coefficients(alpha, p[:, 1], n_links)
    return fourier_row(p[:, 2], s[:, None], c[:, None])


def _travelling(sine: np.ndarray, cosine: np.ndarray, beta: np.ndarray, n_links: int,
                k: int) -> tuple[np.ndarray, np.ndarray]:
    """s, c (B, n-1) of sine sin(k (omega t + j beta)) + cosine cos(k (omega t + j beta))."""
    s_s, c_s = _serpenoid_coefficients(sine, beta, n_links, k=k)
    s_c, c_c = _serpenoid_coefficients(cosine, beta, n_links, k=k, phase=math.pi / 2)
    return s_s + s_c, c_s + c_c


def _harmonic_build(p: np.ndarray, n_links: int, *, second: bool) -> np.ndarray:
    alpha, beta, omega = p[:, 0], p[:, 1], p[:, 2]
    s1, c1 = _serpenoid_coefficients(alpha, beta, n_links)
    s3, c3 = _travelling(p[:, 3], p[:, 4], beta, n_links, 3)
    if second:
        s2, c2 = _travelling(p[:, 5], p[:, 6], beta, n_links, 2)
    else:
        s2, c2 = np.zeros_like(s1), np.zeros_like(c1)
    return fourier_row(omega, np.stack([s1, s2, s3], axis=1), np.stack([c1, c2, c3], axis=1))


def _fourier_build(p: np.ndarray, n_links: int, *, K: int) -> np.ndarray:
    J = n_links - 1
    if p.shape[1] != 1 + 2 * K * J:
        raise ParameterError(f"fourier{K} gaits of a {n_links}-link robot have "
                             f"{1 + 2 * K * J} parameters, got {p.shape[1]}")
    block = p[:, 1:].reshape(len(p), J, K, 2)  # per joint: s_1, c_1, s_2, c_2, ...
    return fourier_row(p[:, 0], block[..., 0].transpose(0, 2, 1),
                       block[..., 1].transpose(0, 2, 1))


def _fourier_embed(g: np.ndarray, n_links: int, *, K: int) -> np.ndarray:
    s, c = _serpenoid_coefficients(g[:, 0], g[:, 1], n_links)
    J = n_links - 1
    block = np.zeros((len(g), J, K, 2))
    block[:, :, 0, 0], block[:, :, 0, 1] = s, c
    return np.column_stack([g[:, 2], block.reshape(len(g), -1)])


def _pad(g: np.ndarray, n_links: int, *, width: int) -> np.ndarray:
    return np.column_stack([g, np.zeros((len(g), width - 3))])


def _copy(g: np.ndarray, n_links: int) -> np.ndarray:
    return g.copy()


def _bounds(space: SearchSpace) -> tuple[np.ndarray, np.ndarray]:
    return space.lower, space.upper


def family(name: str, *, n_links: int = 6, space: SearchSpace = SearchSpace()) -> GaitFamily:
    """The gait family ``name`` for an ``n_links`` robot, bounded by ``space`` where shared.

    The serpenoid's parameters keep the bounds of ``space`` (eq. 24) in every family, so
    each family's box contains the serpenoid's. Added parameters: ``taper`` tau in
    [-1, 1]; an added harmonic's coefficients each in [-45, 45] deg; a ``fourier`` coefficient of the first harmonic in [-alpha_max, alpha_max], of a
    higher one in [-45, 45] deg. The bounds leave joint angles above alpha_max possible;
    the families study admits a gait only within it
    (:func:`snakemj.study.families.peak_angle`).

    Raises:
        ParameterError: for an unknown name, listing the known ones.
    """
    lo, hi = _bounds(space)
    n_links = int(n_links)
    amp = math.radians(HARMONIC_MAX_DEG)
    if name == "serpenoid":
        return GaitFamily(name, ("alpha", "beta", "omega"), ("rad", "rad", "rad/s"), lo, hi,
                          (1,), _serpenoid_build, _copy)
    if name == "taper":
        return GaitFamily(name, ("alpha", "beta", "omega", "taper"),
                          ("rad", "rad", "rad/s", "1"), np.append(lo, -TAPER_MAX),
                          np.append(hi, TAPER_MAX), (1,), _taper_build, partial(_pad, width=4))
    if name in ("harmonic", "harmonic2"):
        second = name == "harmonic2"
        names = ("alpha", "beta", "omega", "s3", "c3") + (("s2", "c2") if second else ())
        extra_lo, extra_hi = [-amp, -amp] * (1 + second), [amp, amp] * (1 + second)
        return GaitFamily(name, names, ("rad", "rad", "rad/s") + ("rad",) * (len(names) - 3),
                          np.append(lo, extra_lo), np.append(hi, extra_hi),
                          (1, 2, 3) if second else (1, 3), partial(_harmonic_build, second=second),
                          partial(_pad, width=len(names)))
    if name in FOURIER:
        K = int(name[-1])
        J = n_links - 1
        names = ("omega",) + tuple(f"{sc}{k}_{j}" for j in range(J) for k in range(1, K + 1)
                                   for sc in ("s", "c"))
        # The first harmonic spans the serpenoid's amplitudes; higher ones the added
        # harmonic's of the harmonic families.
        a_max = np.array([hi[0] if n.startswith(("s1_", "c1_")) else amp for n in names[1:]])
        return GaitFamily(name, names, ("rad/s",) + ("rad",) * (len(names) - 1),
                          np.append(lo[2], -a_max), np.append(hi[2], a_max),
                          tuple(range(1, K + 1)), partial(_fourier_build, K=K),
                          partial(_fourier_embed, K=K))
    raise ParameterError(f"gait family must be one of {', '.join(FAMILIES)}, got {name!r}")


FOURIER: tuple[str, ...] = ("fourier1", "fourier2", "fourier3")
FAMILIES: tuple[str, ...] = ("serpenoid", "taper", "harmonic", "harmonic2") + FOURIER

# Which families each family contains (besides itself): a front of one of these, written in
# the containing family's parameters by :func:`convert`, is a front of that family too.
CONTAINS: dict[str, tuple[str, ...]] = {
    "serpenoid": (),
    "taper": ("serpenoid",),
    "harmonic": ("serpenoid",),
    "harmonic2": ("serpenoid", "harmonic"),
    "fourier1": ("serpenoid", "taper"),
    "fourier2": ("serpenoid", "taper", "fourier1"),
    "fourier3": ("serpenoid", "taper", "harmonic", "harmonic2", "fourier1", "fourier2"),
}


def convert(src: GaitFamily, params: np.ndarray, dst: GaitFamily, n_links: int) -> np.ndarray:
    """The gaits ``params`` (B, P_src) of ``src`` as parameters (B, P_dst) of ``dst``.

    The two give the same joint references (to rounding); ``dst`` must contain ``src``
    (:data:`CONTAINS`).

    Raises:
        ParameterError: where ``dst`` does not contain ``src``.
    """
    params = src.check(params)
    if src.name == dst.name:
        return params.copy()
    if src.name not in CONTAINS.get(dst.name, ()):
        raise ParameterError(f"the {dst.name} family does not contain {src.name} gaits")
    if src.name == "serpenoid":
        return dst.from_serpenoid(params, n_links)
    if dst.name == "harmonic2":  # from harmonic: no 2nd harmonic
        return np.column_stack([params, np.zeros((len(params), 2))])
    s, c = fourier_coefficients(src.waveforms(params, n_links), n_links)  # (B, K', n-1)
    K = len(dst.harmonics)
    pad = ((0, 0), (0, K - s.shape[1]), (0, 0))
    s, c = np.pad(s, pad), np.pad(c, pad)
    block = np.stack([s, c], axis=-1).transpose(0, 2, 1, 3)  # (B, n-1, K, 2)
    return np.column_stack([params[:, src.names.index("omega")],
                            block.reshape(len(params), -1)])
