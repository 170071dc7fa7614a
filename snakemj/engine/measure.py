"""Cycle-averaged measurements shared by every time-stepping backend.

A backend samples, at the start of every step k (time k dt), the input power,
the centre of mass, the mean link angle (heading), the tracking error and,
where it can, the dissipated power. :class:`CycleMeter` turns these samples
into half-cycle averages and decides when the gait has reached its periodic
steady state.

Why half cycles: the serpenoid gait satisfies phi(t + T/2) = -phi(t), the mirror
image, and viscous friction is mirror-symmetric, so on the periodic orbit the
second half of every cycle is the mirror image of the first. Two windows use it:

* ``half`` (the default): one half cycle is the whole measurement. Its steady
  test is the mirror test on the state at the half's two ends: the body velocity
  xi = (u_x, u_y, theta_0') (centre-of-mass velocity in the frame of link 0, and
  that link's rate) must come back mirrored, xi(t + T/2) = (u_x, -u_y, -theta_0')(t).
  On the orbit the half-cycle mean power is the cycle's; the cycle's displacement
  is twice the half's component along the mirror axis, the mean of the mean
  link angle at the two ends (which mirror about it); its sign is taken against
  the cycle's circular mean heading, as in the ``cycle`` window. Lateral speed and heading
  drift vanish on a mirror-symmetric orbit by construction, so this window
  reports them (and the drift angle) as NaN: not measured.
* ``cycle``: equal consecutive half-cycle averages of power and of |CoM
  displacement|, values averaged over the last whole cycle (two halves).

Gaits of a family with even harmonics (:mod:`snakemj.physics.families`) lack the
mirror symmetry; their unit is the whole cycle (``unit_cycles`` 1): the ``half`` window
then measures one cycle and tests xi(t + T) = xi(t), and ``cycle`` compares consecutive
cycles; on the Coulomb ground their warm start is the orbit of the whole cycle's map
(:func:`unit_mirror` gives each unit's factor). A batch shares one unit (:func:`measure_unit`).

Averages use the rectangle rule, which is spectrally accurate for periodic
samples on an exact period grid (dt = T / (2 N_half), or T / N_cycle).
"""

from __future__ import annotations

import numpy as np

from snakemj.physics.families import half_wave_symmetric

from snakemj.engine.timings import timed

SPEED_ATOL = 1.0e-6  # m/s, absolute slack of the steady-state test for gaits that barely move
WINDOWS: tuple[str, ...] = ("half", "cycle")
MIRROR = np.array([1.0, -1.0, -1.0])  # xi = (u_x, u_y, theta_0') half a cycle later, on the orbit
UNITS: tuple[float, ...] = (0.5, 1.0)  # cycles per measured unit: half-wave symmetric or not


def measure_unit(gaits: np.ndarray, n_links: int) -> float:
    """The cycles in one measured unit of a batch: 0.5 where every gait is half-wave symmetric.

    A gait of a family with even harmonics (:mod:`snakemj.physics.families`) has no mirror
    image half a cycle on, so its unit is the whole cycle and its test the periodicity of xi.
    """
    return 0.5 if half_wave_symmetric(gaits, n_links).all() else 1.0


def unit_mirror(unit: float) -> np.ndarray:
    """(3,) what the body velocity xi is multiplied by one unit later on the periodic orbit.

    :data:`MIRROR` after half a cycle of a half-wave symmetric gait, 1 (xi(t + T) = xi(t))
    after a whole cycle.
    """
    return MIRROR if unit == 0.5 else np.ones(3)


def body_velocity(w_dot: np.ndarray, theta0: np.ndarray, rate: np.ndarray) -> np.ndarray:
    """xi = (u_x, u_y, theta_0'): the CoM velocity w' (.., 2) in the frame of link 0 and its rate.

    Args:
        w_dot: (..., 2) world-frame CoM velocity, m/s. theta0, rate: (...) link 0's angle
            (rad) and rate (rad/s).

    Returns:
        (..., 3) array, m/s, m/s, rad/s (what the ``half`` window's mirror test compares).
    """
    c, s = np.cos(theta0), np.sin(theta0)
    return np.stack([c * w_dot[..., 0] + s * w_dot[..., 1], c * w_dot[..., 1] - s * w_dot[..., 0],
                     rate], axis=-1)


class CycleMeter:
    """Accumulates per-step samples of B gaits into half-cycle averages.

    Args:
        settle_steps: (B,) steps before the first measured half cycle.
        half_steps: (B,) steps per half cycle.
        dt: (B,) time step of each gait, s.
        min_cycles: cycles measured before the steady test may pass (a multiple of 1/2).
        max_cycles: cycles measured at most.
        rtol: relative tolerance of the steady test: between consecutive
            half-cycle averages (``cycle``), or of the mirror mismatch of xi
            against the half-cycle speed (``half``; theta_0' counts times ``lever``).
        window: ``half`` or ``cycle`` (see the module docstring).
        lever: m, turns the rate mismatch into a velocity (the link half-length).
        unit_cycles: cycles per unit (:data:`UNITS`): 0.5, the half cycles above, or 1 for
            gaits without the half-wave symmetry. With 1, ``half_steps`` counts the steps of
            a whole cycle, the ``half`` window measures one cycle and tests xi for
            periodicity, xi(t + T) = xi(t), and ``cycle`` compares consecutive cycles.
    """

    def __init__(
        self,
        settle_steps: np.ndarray,
        half_steps: np.ndarray,
        dt: np.ndarray,
        *,
        min_cycles: int,
        max_cycles: int,
        rtol: float,
        window: str = "cycle",
        lever: float = 1.0,
        unit_cycles: float = 0.5,
    ) -> None:
        if window not in WINDOWS:
            raise ValueError(f"window must be one of {', '.join(WINDOWS)}, got {window!r}")
        if unit_cycles not in UNITS:
            raise ValueError(f"unit_cycles must be one of {UNITS}, got {unit_cycles!r}")
        self.unit = float(unit_cycles)
        self.mirror = unit_mirror(self.unit)
        self.window = window
        self.lever = float(lever)
        self.settle = np.asarray(settle_steps, dtype=np.int64)
        self.half = np.asarray(half_steps, dtype=np.int64)
        self.dt = np.asarray(dt, dtype=float)
        per_cycle = 1.0 / self.unit
        self.min_halves = max(int(round(per_cycle * min_cycles)), 1 if window == "half" else 2)
        self.max_halves = max(int(round(per_cycle * max_cycles)), self.min_halves)
        self.rtol = float(rtol)
        B, H = self.settle.shape[0], self.max_halves
        self.power = np.zeros((B, H))
        self.dissipated = np.zeros((B, H))
        self.heading_cos = np.zeros((B, H))  # sums of cos / sin of the mean link angle
        self.heading_sin = np.zeros((B, H))
        self.com = np.full((B, H + 1, 2), np.nan)
        self.heading = np.full((B, H + 1), np.nan)
        self.body = np.full((B, H + 1, 3), np.nan)  # xi at the half boundaries
        self.mirror_error = np.full(B, np.nan)
        self.max_error = np.zeros(B)
        self.peak_power = np.zeros(B)
        self.halves_done = np.zeros(B, dtype=np.int64)  # complete halves with end boundary
        self.steady = np.zeros(B, dtype=bool)
        self.failed = np.zeros(B, dtype=bool)

    @property
    def done(self) -> np.ndarray:
        """(B,) True once a gait is steady, failed, or out of cycles."""
        return self.steady | self.failed | (self.halves_done >= self.max_halves)

    def add(
        self,
        k0: int,
        power: np.ndarray,
        com: np.ndarray,
        heading: np.ndarray,
        error: np.ndarray,
        dissipated: np.ndarray | None = None,
        rows: np.ndarray | None = None,
        body: np.ndarray | None = None,
    ) -> None:
        """Add samples k0 .. k0+K-1: :meth:`add_sums`, then :meth:`add_boundaries`.

        Args:
            k0: global step index of the first sample.
            power: (b, K) input power, W. com: (b, K, 2) m. heading: (b, K) rad.
            error: (b, K) max |phi - phi_r| over joints, rad.
            dissipated: (b, K) W, or None.
            rows: (b,) which of the B gaits these are (default: all, in order).
            body: (b, K, 3) xi = (u_x, u_y m/s, theta_0' rad/s); needed by ``half``.
        """
        rows = np.arange(self.settle.shape[0]) if rows is None else np.asarray(rows)
        self.add_sums(k0, power, com, heading, error, dissipated, rows)
        where = self.boundaries(k0, power.shape[1], rows)
        self.add_boundaries(k0, power.shape[1], rows, where, com[where], heading[where],
                            None if body is None else body[where])

    @timed("meter sums")
    def add_sums(
        self,
        k0: int,
        power: np.ndarray,
        com: np.ndarray,
        heading: np.ndarray,
        error: np.ndarray,
        dissipated: np.ndarray | None,
        rows: np.ndarray,
    ) -> None:
        """The per-step part of :meth:`add`: half-cycle sums, peaks, errors and failures.

        Arguments as :meth:`add` (``com`` only flags a gait that failed: not finite).
        """
        K = power.shape[1]
        k = k0 + np.arange(K)[None, :]
        rel = k - self.settle[rows, None]
        h = np.floor_divide(rel, self.half[rows, None])
        bad = ~(np.isfinite(power).all(1) & np.isfinite(com).all((1, 2)))
        self.failed[rows[bad]] = True
        inside = (rel >= 0) & (h < self.max_halves)
        r_idx = np.broadcast_to(rows[:, None], h.shape)
        np.add.at(self.power, (r_idx[inside], h[inside]), power[inside])
        if dissipated is not None:
            np.add.at(self.dissipated, (r_idx[inside], h[inside]), dissipated[inside])
        np.add.at(self.heading_cos, (r_idx[inside], h[inside]), np.cos(heading[inside]))
        np.add.at(self.heading_sin, (r_idx[inside], h[inside]), np.sin(heading[inside]))
        peak = np.where(inside, np.abs(np.nan_to_num(power, nan=np.inf)), 0.0).max(1)
        self.peak_power[rows] = np.maximum(self.peak_power[rows], peak)
        err = np.where(rel >= 0, error, 0.0)
        self.max_error[rows] = np.maximum(self.max_error[rows], np.nan_to_num(err, nan=np.inf).max(1))

    def boundaries(self, k0: int, K: int, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(i, k): the samples of a chunk (rows, steps k0 .. k0+K-1) on half-cycle boundaries.

        They depend on step counts alone, in row-major order.
        """
        rel = k0 + np.arange(K)[None, :] - self.settle[rows, None]
        return np.nonzero((rel >= 0) & (np.remainder(rel, self.half[rows, None]) == 0)
                          & (rel <= self.max_halves * self.half[rows, None]))

    @timed("meter boundaries")
    def add_boundaries(
        self,
        k0: int,
        K: int,
        rows: np.ndarray,
        where: tuple[np.ndarray, np.ndarray],
        com: np.ndarray,
        heading: np.ndarray,
        body: np.ndarray | None = None,
    ) -> None:
        """The boundary samples of a chunk alone (those :meth:`boundaries` lists), and the test.

        The second part of :meth:`add`. With the ``half`` window the steady test reads
        boundary samples only, so a caller may call this before :meth:`add_sums` to learn
        which gaits are done before the rest of the chunk is reduced (a gait that failed
        in the chunk may then pass the test first; :meth:`results` still reports it failed).

        Args:
            where: :meth:`boundaries` of this chunk, the m samples (i, k).
            com: (m, 2) m, heading: (m,) rad, body: (m, 3) or None, at those samples.
        """
        rows = np.asarray(rows)
        bi, bk = where
        h = (k0 + bk - self.settle[rows[bi]]) // self.half[rows[bi]]
        self.com[rows[bi], h] = com
        self.heading[rows[bi], h] = heading
        if body is not None:
            self.body[rows[bi], h] = body
        self.halves_done[rows] = self.halves_through(k0 + K - 1, rows)
        self._test(rows)

    def halves_through(self, last: int, rows: np.ndarray) -> np.ndarray:
        """(b,) complete halves once samples up to step ``last`` are in (0 to max_halves).

        It depends on step counts alone, so a caller knows before simulating a chunk
        whether it can end a half (only then can :attr:`done` change, bar a failure).
        """
        return np.clip(np.floor_divide(last - self.settle[rows], self.half[rows]), 0,
                       self.max_halves)

    def _half_values(self, rows: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        P = self.power[rows, h] / self.half[rows]
        d = self.com[rows, h + 1] - self.com[rows, h]
        return P, np.hypot(d[:, 0], d[:, 1])

    def _test(self, rows: np.ndarray) -> None:
        hd = self.halves_done[rows]
        ok = (hd >= self.min_halves) & ~self.steady[rows] & ~self.failed[rows]
        if not ok.any():
            return
        r = rows[ok]
        h = hd[ok] - 1
        P1, d1 = self._half_values(r, h)
        T_half = self.half[r] * self.dt[r]
        if self.window == "half":
            speed = np.abs(self._along(r, h)) / T_half
            mismatch = self._mirror_mismatch(r, h)
            self.mirror_error[r] = mismatch / np.maximum(speed, SPEED_ATOL)
            self.steady[r] = mismatch <= self.rtol * speed + SPEED_ATOL
            return
        P0, d0 = self._half_values(r, h - 1)
        power_ok = np.abs(P1 - P0) <= self.rtol * np.abs(0.5 * (P1 + P0))
        speed_ok = np.abs(d1 - d0) / T_half <= self.rtol * 0.5 * (d1 + d0) / T_half + SPEED_ATOL
        self.steady[r] = power_ok & speed_ok

    def _mirror_mismatch(self, rows: np.ndarray, h: np.ndarray) -> np.ndarray:
        """max |mirrored xi(end) - xi(start)| of half h, the rate times ``lever``, m/s."""
        diff = self.body[rows, h + 1] * self.mirror - self.body[rows, h]
        diff[:, 2] *= self.lever
        return np.abs(diff).max(axis=1)

    def _axis(self, rows: np.ndarray, h: np.ndarray) -> np.ndarray:
        """Unit mirror axis of half h: the mean of the mean link angle at its two ends."""
        a = 0.5 * (self.heading[rows, h] + self.heading[rows, h + 1])
        return np.stack([np.cos(a), np.sin(a)], axis=1)

    def _along(self, rows: np.ndarray, h: np.ndarray) -> np.ndarray:
        d = self.com[rows, h + 1] - self.com[rows, h]
        return (d * self._axis(rows, h)).sum(1)

    def results(self) -> dict[str, np.ndarray]:
        """Averages over the last measured whole cycle of each gait.

        Returns:
            dict of (B,) arrays: ``power`` W, ``dissipated`` W, ``speed`` m/s
            (|CoM displacement| / T, negative when travel opposes the mean body
            heading, the circular mean over the cycle of the mean link angle), ``vx``, ``vy`` m/s (world frame), ``lateral_speed`` m/s
            (travel normal to the mean heading), ``heading_rate`` rad/s,
            ``drift_angle`` rad (travel direction minus mean heading),
            ``mirror_error`` (``half``: mirror mismatch / half-cycle speed at
            the last test, else NaN),
            ``max_tracking_error`` rad, ``peak_power`` W (max |sample|),
            ``steady`` bool, ``cycles`` (measured
            whole cycles, float), ``failed`` bool.
        """
        rows = np.arange(self.settle.shape[0])
        T = 2 * self.half * self.dt
        if self.window == "half" and self.unit == 1.0:
            T = self.half * self.dt
            power, dissipated, disp, motion = self._last_cycle(rows, T, units=1)
            enough = 1
        elif self.window == "half":
            power, dissipated, disp, motion = self._last_half(rows, T)
            enough = 1
        else:
            power, dissipated, disp, motion = self._last_cycle(rows, T)
            enough = 2
        speed, lateral, heading_rate, drift = motion
        failed = self.failed | (self.halves_done < enough)
        out = {
            "power": power,
            "dissipated": dissipated,
            "speed": speed,
            "vx": disp[:, 0] / T,
            "vy": disp[:, 1] / T,
            "lateral_speed": lateral,
            "heading_rate": heading_rate,
            "drift_angle": drift,
            "mirror_error": self.mirror_error.copy(),
            "max_tracking_error": self.max_error,
            "peak_power": self.peak_power,
            "steady": self.steady & ~failed,
            "cycles": self.halves_done * self.unit,
            "failed": failed,
        }
        for key in ("power", "dissipated", "speed", "vx", "vy", "lateral_speed",
                    "heading_rate", "drift_angle"):
            out[key] = np.where(failed, np.nan, out[key])
        return out

    def _last_half(self, rows: np.ndarray, T: np.ndarray) -> tuple:
        """Means over the last measured half of each gait (the ``half`` window).

        Returns:
            power W (B,), dissipated W (B,), the cycle's displacement (B, 2) m, and
            (speed m/s, then NaN lateral speed, heading rate and drift angle: not
            measured on the mirror-symmetric orbit).
        """
        n_half = self.half
        nan = np.full(rows.size, np.nan)
        h1 = np.maximum(self.halves_done - 1, 0)
        power = self.power[rows, h1] / n_half
        dissipated = self.dissipated[rows, h1] / n_half
        axis = self._axis(rows, h1)
        along = self._along(rows, h1)
        disp = 2.0 * along[:, None] * axis  # the cycle's, by the mirror symmetry
        # The cycle's circular mean heading is the axis, or its opposite where the
        # heading swings more than 90 deg off it (sum of cos(psi - a) < 0).
        facing = (axis[:, 0] * self.heading_cos[rows, h1]
                  + axis[:, 1] * self.heading_sin[rows, h1])
        speed = np.where(facing >= 0, 2.0, -2.0) * along / T
        return power, dissipated, disp, (speed, nan, nan, nan)

    def _last_cycle(self, rows: np.ndarray, T: np.ndarray, units: int = 2) -> tuple:
        """Means over the last two measured halves of each gait (the ``cycle`` window).

        With ``units`` 1, over the last measured unit alone (a whole cycle of a gait
        without the half-wave symmetry; T its duration).

        Returns:
            power W (B,), dissipated W (B,), displacement (B, 2) m, and (speed m/s,
            lateral speed m/s, heading rate rad/s, drift angle rad), each (B,).
        """
        n_half = self.half
        h1 = np.maximum(self.halves_done - 1, units - 1)
        h0 = h1 - (units - 1)
        if units == 1:
            power = self.power[rows, h1] / n_half
            dissipated = self.dissipated[rows, h1] / n_half
        else:
            power = (self.power[rows, h0] + self.power[rows, h1]) / (2 * n_half)
            dissipated = (self.dissipated[rows, h0] + self.dissipated[rows, h1]) / (2 * n_half)
        disp = self.com[rows, h1 + 1] - self.com[rows, h0]
        # Mean body heading: circular mean of the mean link angle over the cycle. On a
        # mirror-symmetric orbit it lies along the mirror axis, the axis of travel; the
        # heading at one instant can be far off it (a curled body at small beta).
        hx = self.heading_cos[rows, h1] + (self.heading_cos[rows, h0] if units == 2 else 0.0)
        hy = self.heading_sin[rows, h1] + (self.heading_sin[rows, h0] if units == 2 else 0.0)
        norm = np.maximum(np.hypot(hx, hy), 1e-300)
        axis = np.stack([hx / norm, hy / norm], axis=1)
        along = (disp * axis).sum(1)
        across = axis[:, 0] * disp[:, 1] - axis[:, 1] * disp[:, 0]
        dist = np.hypot(disp[:, 0], disp[:, 1])
        speed = np.where(along >= 0, dist, -dist) / T
        heading_rate = (self.heading[rows, h1 + 1] - self.heading[rows, h0]) / T
        return power, dissipated, disp, (speed, across / T, heading_rate,
                                         np.arctan2(across, along))


def measure_cycle(
    power: np.ndarray,
    com: np.ndarray,
    heading: np.ndarray,
    dissipated: np.ndarray,
    dt: np.ndarray,
) -> dict[str, np.ndarray]:
    """One whole cycle of samples on an exact period grid, measured by a :class:`CycleMeter`.

    The measurement of the perfect-tracking orbit (the ``measure`` of
    :func:`snakemj.physics.orbit.periodic_orbit`): the ``cycle`` window over the cycle's
    two halves, with no settling and no steady test to pass (``rtol`` 1).

    Args:
        power: (B, K+1) input power at t_k = k dt, k = 0..K (K even), W.
        com: (B, K+1, 2) centre of mass, m. heading: (B, K+1) mean link angle, rad.
        dissipated: (B, K+1) power dissipated by friction, W.
        dt: (B,) sample spacing, s (K dt is the period).

    Returns:
        The :meth:`CycleMeter.results` dict, each entry (B,).
    """
    B, K = power.shape[0], power.shape[1] - 1
    meter = CycleMeter(np.zeros(B, int), np.full(B, K // 2), dt, min_cycles=1,
                       max_cycles=1, rtol=1.0)
    meter.add(0, power, com, heading, np.zeros((B, K + 1)), dissipated)
    return meter.results()
