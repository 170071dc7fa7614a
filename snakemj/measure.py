"""Cycle-averaged measurements shared by every time-stepping backend.

A backend samples, at the start of every step k (time k dt), the input power,
the centre of mass, the mean link angle (heading), the tracking error and,
where it can, the dissipated power. :class:`CycleMeter` turns these samples
into half-cycle averages and decides when the gait has reached its periodic
steady state.

Why half cycles: the serpenoid gait satisfies phi(t + T/2) = -phi(t), the mirror
image, and viscous friction is mirror-symmetric, so on the periodic orbit the
second half of every cycle is the mirror image of the first. Equal half-cycle
averages of power and of |CoM displacement| are therefore a steady-state test
that costs one cycle instead of two. The reported values are averages over the
last whole cycle (two halves), using the rectangle rule, which is spectrally
accurate for periodic samples on an exact period grid (dt = T / (2 N_half)).
"""

from __future__ import annotations

import numpy as np

SPEED_ATOL = 1.0e-6  # m/s, absolute slack of the steady-state test for gaits that barely move


class CycleMeter:
    """Accumulates per-step samples of B gaits into half-cycle averages.

    Args:
        settle_steps: (B,) steps before the first measured half cycle.
        half_steps: (B,) steps per half cycle.
        dt: (B,) time step of each gait, s.
        min_cycles: whole cycles measured before the steady test may pass.
        max_cycles: whole cycles measured at most.
        rtol: relative tolerance between consecutive half-cycle averages.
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
    ) -> None:
        self.settle = np.asarray(settle_steps, dtype=np.int64)
        self.half = np.asarray(half_steps, dtype=np.int64)
        self.dt = np.asarray(dt, dtype=float)
        self.min_halves = 2 * int(min_cycles)
        self.max_halves = 2 * int(max_cycles)
        self.rtol = float(rtol)
        B, H = self.settle.shape[0], self.max_halves
        self.power = np.zeros((B, H))
        self.dissipated = np.zeros((B, H))
        self.heading_cos = np.zeros((B, H))  # sums of cos / sin of the mean link angle
        self.heading_sin = np.zeros((B, H))
        self.com = np.full((B, H + 1, 2), np.nan)
        self.heading = np.full((B, H + 1), np.nan)
        self.max_error = np.zeros(B)
        self.peak_power = np.zeros(B)
        self.halves_done = np.zeros(B, dtype=np.int64)  # complete halves with end boundary
        self.steady = np.zeros(B, dtype=bool)
        self.failed = np.zeros(B, dtype=bool)

    @property
    def done(self) -> np.ndarray:
        """(B,) True once a gait is steady, failed, or out of cycles."""
        return self.steady | self.failed | (self.halves_done >= self.max_halves)

    def steps_needed(self) -> np.ndarray:
        """(B,) number of samples k = 0..K-1 each gait needs to reach max_cycles."""
        return self.settle + self.max_halves * self.half + 1

    def add(
        self,
        k0: int,
        power: np.ndarray,
        com: np.ndarray,
        heading: np.ndarray,
        error: np.ndarray,
        dissipated: np.ndarray | None = None,
        rows: np.ndarray | None = None,
    ) -> None:
        """Add samples k0 .. k0+K-1.

        Args:
            k0: global step index of the first sample.
            power: (b, K) input power, W. com: (b, K, 2) m. heading: (b, K) rad.
            error: (b, K) max |phi - phi_r| over joints, rad.
            dissipated: (b, K) W, or None.
            rows: (b,) which of the B gaits these are (default: all, in order).
        """
        rows = np.arange(self.settle.shape[0]) if rows is None else np.asarray(rows)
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
        boundary = (rel >= 0) & (np.remainder(rel, self.half[rows, None]) == 0) & (h <= self.max_halves)
        bi, bk = np.nonzero(boundary)
        self.com[rows[bi], h[bi, bk]] = com[bi, bk]
        self.heading[rows[bi], h[bi, bk]] = heading[bi, bk]
        last = k0 + K - 1
        self.halves_done[rows] = np.clip(
            np.floor_divide(last - self.settle[rows], self.half[rows]), 0, self.max_halves
        )
        self._test(rows)

    def _half_values(self, rows: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        P = self.power[rows, h] / self.half[rows]
        d = self.com[rows, h + 1] - self.com[rows, h]
        return P, np.hypot(d[:, 0], d[:, 1])

    def _test(self, rows: np.ndarray) -> None:
        hd = self.halves_done[rows]
        ok = (hd >= max(self.min_halves, 2)) & ~self.steady[rows] & ~self.failed[rows]
        if not ok.any():
            return
        r = rows[ok]
        h = hd[ok] - 1
        P1, d1 = self._half_values(r, h)
        P0, d0 = self._half_values(r, h - 1)
        T_half = self.half[r] * self.dt[r]
        power_ok = np.abs(P1 - P0) <= self.rtol * np.abs(0.5 * (P1 + P0))
        speed_ok = np.abs(d1 - d0) / T_half <= self.rtol * 0.5 * (d1 + d0) / T_half + SPEED_ATOL
        self.steady[r] = power_ok & speed_ok

    def results(self) -> dict[str, np.ndarray]:
        """Averages over the last measured whole cycle of each gait.

        Returns:
            dict of (B,) arrays: ``power`` W, ``dissipated`` W, ``speed`` m/s
            (|CoM displacement| / T, negative when travel opposes the mean body
            heading, the circular mean over the cycle of the mean link angle), ``vx``, ``vy`` m/s (world frame), ``lateral_speed`` m/s
            (travel normal to the mean heading), ``heading_rate`` rad/s,
            ``drift_angle`` rad (travel direction minus mean heading),
            ``max_tracking_error`` rad, ``peak_power`` W (max |sample|),
            ``steady`` bool, ``cycles`` (measured
            whole cycles, float), ``failed`` bool.
        """
        B = self.settle.shape[0]
        rows = np.arange(B)
        h1 = np.maximum(self.halves_done - 1, 1)
        h0 = h1 - 1
        n_half = self.half
        T = 2 * n_half * self.dt
        power = (self.power[rows, h0] + self.power[rows, h1]) / (2 * n_half)
        dissipated = (self.dissipated[rows, h0] + self.dissipated[rows, h1]) / (2 * n_half)
        disp = self.com[rows, h1 + 1] - self.com[rows, h0]
        # Mean body heading: circular mean of the mean link angle over the cycle. On a
        # mirror-symmetric orbit it lies along the mirror axis, the axis of travel; the
        # heading at one instant can be far off it (a curled body at small beta).
        hx = self.heading_cos[rows, h0] + self.heading_cos[rows, h1]
        hy = self.heading_sin[rows, h0] + self.heading_sin[rows, h1]
        norm = np.maximum(np.hypot(hx, hy), 1e-300)
        axis = np.stack([hx / norm, hy / norm], axis=1)
        along = (disp * axis).sum(1)
        across = axis[:, 0] * disp[:, 1] - axis[:, 1] * disp[:, 0]
        dist = np.hypot(disp[:, 0], disp[:, 1])
        speed = np.where(along >= 0, dist, -dist) / T
        failed = self.failed | (self.halves_done < 2)
        out = {
            "power": power,
            "dissipated": dissipated,
            "speed": speed,
            "vx": disp[:, 0] / T,
            "vy": disp[:, 1] / T,
            "lateral_speed": across / T,
            "heading_rate": (self.heading[rows, h1 + 1] - self.heading[rows, h0]) / T,
            "drift_angle": np.arctan2(across, along),
            "max_tracking_error": self.max_error,
            "peak_power": self.peak_power,
            "steady": self.steady & ~failed,
            "cycles": self.halves_done / 2.0,
            "failed": failed,
        }
        for key in ("power", "dissipated", "speed", "vx", "vy", "lateral_speed",
                    "heading_rate", "drift_angle"):
            out[key] = np.where(failed, np.nan, out[key])
        return out
