"""The result of scoring a batch of gaits: :class:`Evaluation`, its fields and the
columns of result tables (:func:`snakemj.engine.evaluate.evaluate` returns it).

Definitions (all backends):

* ``power`` (W): mean over a gait cycle at periodic steady state of the input
  power sum_j u_j phi_j' (eq. 22, u doing positive work on phi); with the half
  window, over a half cycle, which on the mirror-symmetric orbit is the same.
* ``speed`` (m/s): |CoM displacement over a cycle| / T (with the half window,
  twice the half's displacement along the mirror axis), with the
  sign of its projection on the mean body heading (mean link angle). This is
  the forward speed of eq. 23 measured along the snake's own direction of
  travel, so that a heading offset left by the start does not bias it.
* ``vx``, ``vy`` (m/s): the same displacement in the world frame;
  ``lateral_speed`` (m/s): its component normal to the mean heading;
  ``heading_rate`` (rad/s): drift of the mean heading; ``drift_angle`` (rad):
  direction of travel minus mean heading.
* ``max_tracking_error`` (rad): max |phi - phi_r| over the measured window
  (zero for the perfect-tracking backend).
* ``mirror_error``: with the ``half`` window, max |mirrored xi(end) - xi(start)|
  of the measured half over its speed (see :mod:`snakemj.engine.measure`); NaN otherwise.
  In that window ``lateral_speed``, ``heading_rate`` and ``drift_angle`` are NaN:
  they vanish on the mirror-symmetric orbit and are not measured.
* ``steady``: the steady-state test passed within ``Simulation.steady_rtol``: the
  mirror test on the body velocity (half window) or consecutive half-cycle averages
  (cycle window); see :mod:`snakemj.engine.measure`.
* ``status``: ``ok``, ``not_steady`` (numbers kept, steady state not reached
  within ``max_cycles``) or ``unstable`` (NaN or MuJoCo reset; numbers are NaN).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    import pandas

FIELDS: tuple[str, ...] = (
    "power", "speed", "vx", "vy", "lateral_speed", "heading_rate", "drift_angle",
    "dissipated", "max_tracking_error", "mirror_error", "cycles",
)
GAIT_COLUMNS: tuple[str, ...] = ("alpha_deg", "beta_deg", "omega_rad_s")
# Column name of each measured field: the field and its unit.
FIELD_COLUMNS: dict[str, str] = {
    "power": "power_W", "speed": "speed_m_s", "vx": "vx_m_s", "vy": "vy_m_s",
    "lateral_speed": "lateral_speed_m_s", "heading_rate": "heading_rate_rad_s",
    "drift_angle": "drift_angle_rad", "dissipated": "dissipated_W",
    "max_tracking_error": "max_tracking_error_rad", "mirror_error": "mirror_error",
    "cycles": "cycles",
}
# The columns of every result table (snakemj.output.tables), in order.
RESULT_COLUMNS: tuple[str, ...] = (
    GAIT_COLUMNS + tuple(FIELD_COLUMNS[f] for f in FIELDS) + ("steady", "status")
)
_LABELS = ("backend", "ground", "family", "param_columns")  # Evaluation's fields of the batch


@dataclasses.dataclass(frozen=True)
class Evaluation:
    """Results for a batch of B gaits; every array has shape (B,).

    ``dissipated`` is the mean power dissipated by friction (W) where the backend
    measures it (NaN for MuJoCo on the ``contact`` ground).
    """

    gaits: np.ndarray  # (B, 3) alpha rad, beta rad, omega rad/s
    power: np.ndarray  # W
    speed: np.ndarray  # m/s
    vx: np.ndarray  # m/s
    vy: np.ndarray  # m/s
    lateral_speed: np.ndarray  # m/s
    heading_rate: np.ndarray  # rad/s
    drift_angle: np.ndarray  # rad
    dissipated: np.ndarray  # W
    max_tracking_error: np.ndarray  # rad
    mirror_error: np.ndarray  # mirror mismatch / speed of the measured half (NaN: cycle window)
    cycles: np.ndarray  # measured cycles (0.5 per half)
    steady: np.ndarray  # bool
    status: np.ndarray  # str: ok | not_steady | unstable
    backend: str
    ground: str
    family: str = "serpenoid"  # the gait family of ``params`` (snakemj.physics.families)
    # (B, P) the family's parameters (None: the serpenoid's, ``gaits`` itself); ``gaits``
    # then holds their waveforms, what the backends simulated
    params: np.ndarray | None = None
    param_columns: tuple[str, ...] = ("alpha_deg", "beta_deg", "omega_rad_s")

    def __len__(self) -> int:
        return len(self.gaits)

    @property
    def ok(self) -> np.ndarray:
        """(B,) True where the gait produced numbers (status is not ``unstable``)."""
        return self.status != "unstable"

    @property
    def parameters(self) -> np.ndarray:
        """(B, P) the gaits' parameters in their family's units (rad, rad/s, 1)."""
        return self.gaits if self.params is None else self.params

    def _param_values(self) -> dict[str, np.ndarray]:
        """The parameter columns of a result table (angles in degrees), each (B,)."""
        if self.params is None:
            return {"alpha_deg": np.degrees(self.gaits[:, 0]),
                    "beta_deg": np.degrees(self.gaits[:, 1]), "omega_rad_s": self.gaits[:, 2]}
        deg = [c.endswith("_deg") for c in self.param_columns]
        values = np.where(deg, np.degrees(self.params), self.params)
        return dict(zip(self.param_columns, values.T))

    def record(self, i: int) -> dict:
        """Gait i as a flat dict (angles in degrees) for JSON or CSV."""
        if self.params is None:
            out = {
                "alpha_deg": float(np.degrees(self.gaits[i, 0])),
                "beta_deg": float(np.degrees(self.gaits[i, 1])),
                "omega": float(self.gaits[i, 2]),
            }
        else:
            out = {"family": self.family,
                   **{k: float(v[i]) for k, v in self._param_values().items()}}
        for name in FIELDS:
            v = float(getattr(self, name)[i])
            out[name] = v if np.isfinite(v) else None
        out["steady"] = bool(self.steady[i])
        out["status"] = str(self.status[i])
        out["backend"], out["ground"] = self.backend, self.ground
        return out

    def to_dataframe(self) -> pandas.DataFrame:
        """The batch as a table: one row per gait, the columns of a result CSV.

        Returns:
            A (B, len(RESULT_COLUMNS)) DataFrame with the columns :data:`RESULT_COLUMNS`
            (the gait in deg, deg, rad/s, each field with its unit, ``steady``, ``status``)
            holding the arrays' values (NaN where a value is missing); ``attrs`` holds
            ``backend`` and ``ground``.

        Raises:
            ImportError: if pandas is not installed (``pip install "snakemj[pandas]"``).
        """
        try:
            import pandas as pd
        except ImportError:
            raise ImportError('Evaluation.to_dataframe needs pandas: '
                              'pip install "snakemj[pandas]"') from None
        columns = self._param_values()
        columns.update({FIELD_COLUMNS[f]: getattr(self, f) for f in FIELDS})
        columns.update(steady=self.steady, status=self.status)
        frame = pd.DataFrame(columns, columns=list(self.param_columns) + list(RESULT_COLUMNS[3:]))
        frame.attrs.update(backend=self.backend, ground=self.ground)
        if self.params is not None:
            frame.attrs["family"] = self.family
        return frame

    @staticmethod
    def concatenate(parts: Sequence["Evaluation"]) -> "Evaluation":
        """Join evaluations of the same backend and ground, in order."""
        first = parts[0]
        arrays = {
            f.name: np.concatenate([getattr(p, f.name) for p in parts])
            for f in dataclasses.fields(Evaluation)
            if f.name not in _LABELS + ("params",)
        }
        params = None if first.params is None else np.concatenate([p.params for p in parts])
        return Evaluation(**arrays, params=params, **first._labels())

    def take(self, idx: np.ndarray) -> "Evaluation":
        """The sub-batch at indices ``idx``."""
        arrays = {
            f.name: getattr(self, f.name)[idx]
            for f in dataclasses.fields(Evaluation)
            if f.name not in _LABELS + ("params",)
        }
        params = None if self.params is None else self.params[idx]
        return Evaluation(**arrays, params=params, **self._labels())

    def _labels(self) -> dict:
        """The fields that are not per-gait arrays."""
        return {name: getattr(self, name) for name in _LABELS}
