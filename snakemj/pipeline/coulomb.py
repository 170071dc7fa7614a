"""Coulomb friction beside the viscous law: the stages and numbers of a run on the ``coulomb`` ground.

For each friction case of a run on the ``coulomb`` ground:

* the viscous law's reference front of the same robot (perfect tracking, refined as the
  run's own kinematic reference), so that both grounds' optimal gaits are known;
* the viscous-optimal gaits (the viscous reference's refined targets and its top-speed
  gait) simulated on the run's Coulomb model, and the Coulomb model's optimal gaits on the viscous
  law (perfect tracking);
* each scored by its **power excess at matched speed**: P / P_ref(v) - 1 against the other
  ground's reference front at the speed the gait reaches there
  (:func:`snakemj.study.indicators.power_excess`), i.e. how much more power a gait tuned
  for one ground needs on the other than that ground's own optimum at the same speed.

:func:`coulomb_stages` runs the stages; :func:`summarise_coulomb` gives the JSON-ready numbers.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping

import numpy as np

from snakemj.pipeline.reference_study import (
    StageContext,
    grid_points,
    kinematic_objective,
    refine_stage,
    simulate_points,
)
from snakemj.pipeline.reference_summary import (
    CaseReference,
    met_targets,
    reference_record,
)
from snakemj.study.indicators import power_excess, window_of
from snakemj.study.lockstep import BatchObjective
from snakemj.study.reference import ReferenceFront

SPEED_FRACTIONS = tuple(np.round(np.linspace(0.1, 0.9, 9), 2))  # of each front's top speed
WASTE_TOL = 0.01  # a gait counts as wasting power on the other ground beyond 1 %

Points = tuple[np.ndarray, np.ndarray, np.ndarray]  # X (K, 3), power (K,) W, speed (K,) m/s


@dataclasses.dataclass(frozen=True)
class CoulombCase:
    """The Coulomb friction comparison of one friction case."""

    viscous: ReferenceFront  # the viscous law's reference front (perfect tracking)
    viscous_on_coulomb: Points  # the viscous optima simulated on the run's Coulomb model
    coulomb_on_viscous: Points  # the Coulomb model's optima on the viscous law (perfect tracking)


def optima(ref: ReferenceFront) -> np.ndarray:
    """(K, 3) gaits of a reference's last refinement pass (its targets and top speed)."""
    return np.array([r.x for r in ref.passes[-1]]).reshape(-1, 3)


def viscous_reference(ctx: StageContext, friction: str) -> ReferenceFront:
    """The viscous law's reference front of the run's robot (perfect tracking, cached)."""
    robot = ctx.config.robot_for(friction)  # type: ignore[attr-defined]
    objective = kinematic_objective(robot, ground="viscous", nthread=ctx.nthread)
    grid = ctx.kinematic_grid(ctx.config.grid, robot, f"viscous grid {friction}",  # type: ignore[attr-defined]
                              ground="viscous")
    settings = {"stage": "reference", "model": ctx.kinematic_settings(robot, ground="viscous"),
                "grid": grid.metadata["settings"]}
    return refine_stage(ctx, f"reference {friction} (viscous, kinematic)", settings,
                         objective, lambda: grid_points(grid), ctx.settings.refine_kinematic)


def coulomb_stages(ctx: StageContext, references: Mapping[str, CaseReference],
               objective_for: Callable[[str], BatchObjective]) -> dict[str, CoulombCase]:
    """The viscous references and the cross-evaluations of every case.

    Args:
        ctx: The pipeline's stage context (a run on the ``coulomb`` ground).
        references: The run's reference stages, by friction case.
        objective_for: The run's simulation objective of a case (memoised in its store, so
            a second run simulates nothing).
    """
    out = {}
    for f, cref in references.items():
        viscous = viscous_reference(ctx, f)
        robot = ctx.config.robot_for(f)  # type: ignore[attr-defined]
        on_viscous = kinematic_objective(robot, ground="viscous", nthread=ctx.nthread)
        out[f] = CoulombCase(viscous=viscous,
                         viscous_on_coulomb=simulate_points(objective_for(f), optima(viscous)),
                         coulomb_on_viscous=simulate_points(on_viscous, optima(cref.model)))
    return out


def _waste(points: Points, reference: ReferenceFront) -> dict:
    """Power excess of gaits over a reference front at their own speeds (window of the reference)."""
    X, P, v = points
    ok = np.isfinite(P) & np.isfinite(v) & (v > 0)
    window = window_of(reference.front)
    inside = ok & (v >= window.v_lo) & (v <= window.v_hi)
    excess = power_excess(np.column_stack([P[ok], v[ok]]), reference.front, window)
    rows = [{"alpha_deg": float(np.degrees(x[0])), "beta_deg": float(np.degrees(x[1])),
             "omega": float(x[2]), "power": float(p), "speed": float(s),
             "excess_pct": float(100 * e)}
            for x, p, s, e in zip(X[inside], P[inside], v[inside], excess, strict=True)]
    stats = {"n_gaits": int(len(P)), "n_inside": int(inside.sum()),
             "window": [window.v_lo, window.v_hi]}
    if len(excess):
        stats.update(median_pct=float(100 * np.median(excess)),
                     p95_pct=float(100 * np.percentile(excess, 95)),
                     max_pct=float(100 * np.max(excess)),
                     share_above=float(np.mean(excess > WASTE_TOL)))
    return {**stats, "rows": rows}


def _shapes(ref: ReferenceFront) -> list[dict]:
    """The optimal gait at fixed fractions of the front's top speed."""
    pts = met_targets(ref)
    top = float(ref.speed.max())
    rows = []
    for q in SPEED_FRACTIONS:
        r = min(pts, key=lambda p: abs(p.speed - q * top)) if pts else None
        rows.append({"fraction": float(q), "speed": None if r is None else r.speed,
                     "power": None if r is None else r.power,
                     "alpha_deg": None if r is None else float(np.degrees(r.x[0])),
                     "beta_deg": None if r is None else float(np.degrees(r.x[1])),
                     "omega": None if r is None else float(r.x[2])})
    return rows


def summarise_coulomb(config: object, references: Mapping[str, CaseReference],
                  coulomb: Mapping[str, CoulombCase]) -> dict[str, dict]:
    """Per friction case, the ``coulomb`` entry of the summary (JSON-ready).

    Returns:
        ``{friction: {"viscous_reference", "shapes": {"coulomb", "viscous"},
        "viscous_on_coulomb", "coulomb_on_viscous"}}``: the viscous reference's record (top speed,
        convergence, slope), the optimal gaits along both fronts at SPEED_FRACTIONS of
        their top speeds, and the power excess of each ground's optima on the other.
    """
    bounds = config.grid.extent.omega  # type: ignore[attr-defined]
    out = {}
    for f, d in coulomb.items():
        model = references[f].model
        out[f] = {
            "viscous_reference": reference_record(d.viscous, bounds),
            "top_speed": {"coulomb": float(model.speed.max()), "viscous": float(d.viscous.speed.max())},
            "shapes": {"coulomb": _shapes(model), "viscous": _shapes(d.viscous)},
            "viscous_on_coulomb": _waste(d.viscous_on_coulomb, model),
            "coulomb_on_viscous": _waste(d.coulomb_on_viscous, d.viscous),
        }
    return out
