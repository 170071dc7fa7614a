"""Verdicts of the cross-validation: each block's checks against its stated tolerance.

A :class:`Check` is the worst value of one quantity over the rows it covers against the
tolerance ``docs/validation.md`` states for it (the slow tests assert the same bounds); a
block's :class:`Verdict` passes when every check does. A check over no rows (no gait was
left out as not steady, say) passes; a check whose worst value is undefined (NaN: a run
that failed) does not.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, Sequence

from snakemj.study.validate import NormalForces, ValidationRow

# Tolerances, each a bound on the worst |relative difference| (or |ratio - 1|) over its rows.
VISCOUS_TOL = 1.0e-4  # MuJoCo's viscous ground vs eq. 4 under the PD loop, power and speed
CONTACT_TOL = 1.0e-2  # MuJoCo's contact ground vs eq. 4 under the PD loop, power and speed
BALANCE_TOL = 5.0e-4  # MuJoCo's |mean input power / mean dissipation - 1| (the power target)
COULOMB_TOL = 2.0e-2  # MuJoCo's Coulomb contacts vs the analytic Coulomb model, power and speed
COULOMB_RELAXING_SPEED_TOL = 5.0e-2  # speed vs a PD-loop Coulomb run still relaxing (left-out rows)
WEIGHT_TOL = 1.0e-5  # |chain's mean normal force / its weight - 1|
LINK_LOAD_TOL = 1.0e-3  # |a link's mean normal force / m g - 1|
PEAK_LOAD_TOL = 1.0e-2  # |a link's instantaneous normal force / m g - 1|
MOVING_VISCOUS = 0.1  # m/s, rows that move on the viscous law (relative speeds are noise below)
MOVING_DRY = 0.01  # m/s, rows that move on the coulomb ground


@dataclasses.dataclass(frozen=True)
class Check:
    """One quantity's worst value over the rows it covers, against its tolerance."""

    name: str
    worst: float  # the largest value over the rows (NaN where undefined or no rows)
    tolerance: float
    rows: int  # rows checked
    where: str = ""  # the row of the worst value

    @property
    def passed(self) -> bool:
        """Within the tolerance (True over no rows; False for an undefined value)."""
        return self.rows == 0 or (math.isfinite(self.worst) and self.worst <= self.tolerance)

    @property
    def margin(self) -> float:
        """worst / tolerance (0 over no rows, inf for an undefined value)."""
        if self.rows == 0:
            return 0.0
        if not math.isfinite(self.worst) or (self.tolerance == 0 and self.worst > 0):
            return math.inf
        return self.worst / self.tolerance if self.tolerance > 0 else 0.0

    def text(self) -> str:
        """``name worst (tolerance t, at row)``, or ``name: no rows``."""
        if self.rows == 0:
            return f"{self.name}: no rows"
        at = f", {self.where}" if self.where else ""
        return f"{self.name} {self.worst:.2e} (tolerance {self.tolerance:.0e}{at})".replace(
            "tolerance 0e+00", "tolerance 0")


@dataclasses.dataclass(frozen=True)
class Verdict:
    """A block's checks and whether it passed."""

    block: str
    checks: tuple[Check, ...]

    @property
    def passed(self) -> bool:
        return all(c.passed for c in self.checks)

    @property
    def worst(self) -> Check:
        """The check nearest to (or furthest over) its tolerance."""
        return max(self.checks, key=lambda c: c.margin)

    def line(self) -> str:
        """The block's closing line: PASS or FAIL and the worst case."""
        failed = [c for c in self.checks if not c.passed]
        if not failed:
            return (f"{self.block}: PASS, {len(self.checks)} checks within tolerance; worst "
                    f"{self.worst.text()}")
        return (f"{self.block}: FAIL, {len(failed)} of {len(self.checks)} checks over tolerance; "
                f"worst {self.worst.text()}")

    def as_dict(self) -> dict:
        """JSON-ready: ``block``, ``passed``, ``line`` and each check with its ``passed``."""
        return {"block": self.block, "passed": self.passed, "line": self.line(),
                "checks": [{**dataclasses.asdict(c), "passed": c.passed} for c in self.checks]}


def label(row: ValidationRow) -> str:
    """``sliding 60/30/5``: the row's friction case and gait (deg, deg, rad/s)."""
    return f"{row.friction} {row.alpha_deg:g}/{row.beta_deg:g}/{row.omega:g}"


def largest(name: str, rows: Sequence[ValidationRow], value: Callable[[ValidationRow], float],
            tolerance: float) -> Check:
    """The check of ``value`` over ``rows``: its largest value (an undefined one counts as
    the largest) and the row it is at."""
    worst, where = math.nan, ""
    for r in rows:
        v = float(value(r))
        if not math.isfinite(v):
            return Check(name, math.nan, tolerance, len(rows), label(r))
        if not v <= worst:  # also the first row (worst is NaN)
            worst, where = v, label(r)
    return Check(name, worst, tolerance, len(rows), where)


def _relative(name: str, rows, a: str, b: str, tolerance: float) -> list[Check]:
    return [largest(f"{name} {what}", rows, lambda r, w=what: abs(r.rel(a, b, w)), tolerance)
            for what in ("power", "speed")]


def viscous_verdict(rows: Sequence[ValidationRow]) -> Verdict:
    """The viscous block: MuJoCo's two grounds against eq. 4 over the moving gaits
    (|v| > 0.1 m/s), and the viscous ground's energy balance on every gait."""
    moving = [r for r in rows if abs(r.speed["analytic"]) > MOVING_VISCOUS]
    checks = (_relative("mujoco-viscous vs analytic", moving, "mujoco-viscous", "analytic",
                        VISCOUS_TOL)
              + _relative("mujoco-contact vs analytic", moving, "mujoco-contact", "analytic",
                          CONTACT_TOL)
              + [largest("mujoco-viscous |P/dissipation - 1|", rows, lambda r: r.balance,
                         BALANCE_TOL)])
    return Verdict("viscous", tuple(checks))


def coulomb_verdict(rows: Sequence[ValidationRow],
                    forces: Sequence[NormalForces] = ()) -> Verdict:
    """The Coulomb block: MuJoCo's contacts against the analytic Coulomb model over the moving gaits
    (|v| > 0.01 m/s) that are steady; those left out as not steady against the PD-loop run
    (speed looser: it is still relaxing) and against the perfect-tracking model run to its
    steady state (which must get there); the energy balance; the normal forces."""
    moving = [r for r in rows if abs(r.speed["analytic"]) > MOVING_DRY]
    steady = [r for r in moving if r.steady("mujoco-coulomb", "analytic")]
    left = [r for r in moving if not r.steady("mujoco-coulomb", "analytic")]
    a = "mujoco-coulomb"
    checks = _relative("mujoco-coulomb vs analytic (steady)", steady, a, "analytic", COULOMB_TOL)
    checks += [
        largest("mujoco-coulomb vs analytic (not steady) power", left,
                lambda r: abs(r.rel(a, "analytic", "power")), COULOMB_TOL),
        largest("mujoco-coulomb vs analytic (not steady) speed", left,
                lambda r: abs(r.rel(a, "analytic", "speed")), COULOMB_RELAXING_SPEED_TOL),
    ]
    checks += _relative("mujoco-coulomb vs kinematic-steady (not steady)", left, a,
                        "kinematic-steady", COULOMB_TOL)
    checks.append(largest("kinematic-steady runs still not steady", left,
                          lambda r: 0.0 if r.steady("kinematic-steady") else 1.0, 0.0))
    checks.append(largest("mujoco-coulomb |P/dissipation - 1|", rows, lambda r: r.balance,
                          BALANCE_TOL))
    checks += _load_checks(forces)
    return Verdict("coulomb", tuple(checks))


def _load_checks(forces: Sequence[NormalForces]) -> list[Check]:
    if not forces:
        return []

    def check(name: str, values: list[tuple[float, str]], tolerance: float) -> Check:
        worst, where = max(values, key=lambda v: v[0] if math.isfinite(v[0]) else math.inf)
        return Check(name, worst, tolerance, len(values), where)

    return [
        check("|chain's normal force / weight - 1|",
              [(abs(f.total - 1.0), f.friction) for f in forces], WEIGHT_TOL),
        check("|link's mean normal force / m g - 1|",
              [(max(abs(m - 1.0) for m in f.mean), f.friction) for f in forces], LINK_LOAD_TOL),
        check("|link's normal force / m g - 1|",
              [(max(abs(f.low - 1.0), abs(f.high - 1.0)), f.friction) for f in forces],
              PEAK_LOAD_TOL),
    ]
