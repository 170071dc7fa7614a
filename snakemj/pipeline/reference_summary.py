"""Running the reference stages, and what their data show (the ``reference`` summary).

:func:`reference_stages` runs the stages of :mod:`snakemj.pipeline.reference_study` for every case;
:func:`summarise_reference` turns them into the JSON-ready numbers the report quotes:

* ``reference``: each reference front, how it converged, and the slope d(omega)/d(v_x) on a
  stated interior with a bootstrap interval;
* ``table1``: every front of the run (grid, PA as predicted and re-simulated, AS) against
  the reference: the report's MSE, DI, S beside IGD+, epsilon, hypervolume ratio and power
  excess (:mod:`snakemj.study.indicators`);
* ``budget``: error against simulations for grids, NSGA-II and PA, and the simulations
  NSGA-II needs to match the report's 9000-gait grid;
* ``study``: the parametrization study over seeds, against the grid and the reference;
* ``omega``: the optimal omega at fixed speeds and the omega ranges within 1 % and 2 %;
* ``robots``: top speed, optimal shape and slope for other numbers of links.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping

import numpy as np

from snakemj.pipeline.reference_study import (
    StageContext,
    budget_stage,
    kinematic_reference,
    model_reference,
    omega_stage,
    robot_stages,
    simulate_points,
    study_stage,
)
from snakemj.study import budget as budget_mod
from snakemj.study.indicators import ReferenceScorer
from snakemj.study.lockstep import BatchObjective
from snakemj.study.metrics import default_ref_point, front_metrics
from snakemj.study.pareto import front_from, front_slope
from snakemj.study.reference import ReferenceFront, RefineSettings, search_moves

HEADLINE = "igd_plus"  # the budget study's error: IGD+ against the kinematic reference
BAND_FRACTIONS = (0.01, 0.02)  # omega ranges whose best power is within 1 % and 2 %
BOUND_TOL = 0.01  # rad/s: a reference point this close to an omega bound is on it
BOOTSTRAP = 2000  # resamples of the slope's confidence interval
REPORT_SLOPE = 0.85
REPORT_BUDGET = 3840  # simulations of the report's NSGA-II run (48 x 80), always on the curve
REPORT_SPEED = (7.0, 7.5)  # m/s, the report's top speed
REPORT_ALPHA = (15.0, 25.0)  # deg
REPORT_BETA = {"sliding": 60.0, "rolling": 70.0}  # deg
BETA_TOL = 10.0  # deg around the report's beta
SHAPE_FRACTIONS = (0.25, 0.5, 0.75)  # of the top speed, where the optimal shape is read


@dataclasses.dataclass(frozen=True)
class CaseReference:
    """The reference stages' data for one friction case."""

    kinematic: ReferenceFront | None  # None: ReferenceSettings.kinematic_reference off
    model: ReferenceFront
    pa_resimulated: tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]  # per PA seed
    budget: Mapping
    study: Mapping
    omega: Mapping


def reference_stages(
    ctx: StageContext, cases: Mapping, stores: Mapping,
    objective_for: Callable[[str], BatchObjective],
) -> tuple[dict[str, CaseReference], dict[str, dict[int, ReferenceFront]]]:
    """Run every reference stage (cheap kinematic fronts first, then the model's)."""
    kin = {f: kinematic_reference(ctx, f, case) if ctx.settings.kinematic_reference else None
           for f, case in cases.items()}
    out = {}
    studies = ctx.settings.studies
    for f, case in cases.items():
        objective = objective_for(f)
        model = model_reference(ctx, f, case, stores[f], objective, kin[f])
        pa = tuple(simulate_points(objective, r.X) for r in case.pa)
        out[f] = CaseReference(
            kinematic=kin[f], model=model, pa_resimulated=pa,
            budget=budget_stage(ctx, f) if studies else {},
            study=study_stage(ctx, f, case.grid) if studies else {},
            omega=omega_stage(ctx, f, kin[f]) if studies else {})
    robots = robot_stages(ctx, list(cases)) if studies else {}
    return out, robots


# --- analysis -----------------------------------------------------------------------------

def _pv(power: object, speed: object) -> np.ndarray:
    P, v = np.asarray(power, dtype=float), np.asarray(speed, dtype=float)
    ok = np.isfinite(P) & np.isfinite(v)
    return front_from(P[ok], v[ok]) if ok.any() else np.zeros((0, 2))


def _scores(front: np.ndarray, reference: ReferenceFront, scorer: ReferenceScorer) -> dict:
    out = dataclasses.asdict(scorer(front))
    if len(front) >= 1:
        m = front_metrics(front, reference.front, ref_point=default_ref_point(reference.front))
        out.update(mse=m.mse, di=m.di, s=m.s, n_points=m.n_points, n_outside=m.n_outside)
    return out


def met_targets(ref: ReferenceFront, rtol: float = 1e-3) -> list:
    """The last pass's searches that met their target speed, sorted by speed."""
    found = [r for r in ref.passes[-1] if np.isfinite(r.target)
             and abs(r.speed / r.target - 1.0) <= rtol]
    return sorted(found, key=lambda r: r.speed)


def slope(ref: ReferenceFront, omega_bounds: tuple[float, float], *, seed: int = 0) -> dict:
    """d(omega)/d(v_x) on the interior of a reference front, with a bootstrap 95 % interval.

    The interior is the refined target points (evenly spaced in speed) whose omega lies
    more than BOUND_TOL inside its bounds: points on a bound follow the bound, not the
    optimum. The grid's own front points are left out (their omegas sit on the grid).
    """
    pts = met_targets(ref)
    w = np.array([r.x[2] for r in pts])
    v = np.array([r.speed for r in pts])
    lo, hi = omega_bounds
    inner = (w > lo + BOUND_TOL) & (w < hi - BOUND_TOL)
    out: dict = {"interior": f"refined targets with omega in ({lo + BOUND_TOL:g}, "
                             f"{hi - BOUND_TOL:g}) rad/s", "n_points": int(inner.sum()),
                 "n_on_bounds": int((~inner).sum()), "value": None, "ci": [None, None],
                 "speed_range": [float(v[inner].min()), float(v[inner].max())]
                 if inner.sum() else [None, None]}
    if inner.sum() < 3:
        return out
    w, v = w[inner], v[inner]
    rng = np.random.default_rng(seed)
    boot = []
    for _ in range(BOOTSTRAP):
        i = rng.integers(0, len(v), len(v))
        if np.unique(v[i]).size >= 2:
            boot.append(front_slope(w[i], v[i]))
    low, high = np.percentile(boot, [2.5, 97.5])
    out.update(value=front_slope(w, v), ci=[float(low), float(high)],
               contains_report=bool(low <= REPORT_SLOPE <= high))
    return out


def reference_record(ref: ReferenceFront, bounds: tuple[float, float]) -> dict:
    return {"points": int(len(ref.power)), "top_speed": float(ref.speed.max()),
            "top_power": float(ref.power[np.argmax(ref.speed)]),
            "targets": int(len(ref.targets)), "targets_met": len(met_targets(ref)),
            "passes": len(ref.passes), "moves": list(ref.moves),
            "search_moves": [search_moves(a, b, RefineSettings.speed_rtol)
                             for a, b in zip(ref.passes, ref.passes[1:])],
            "converged": ref.converged, "n_simulated": ref.n_simulated,
            "slope": slope(ref, bounds)}


def _table1(case: object, cref: CaseReference) -> dict:
    ref = cref.model
    scorer = ReferenceScorer(ref.front)
    out: dict = {"window": dataclasses.asdict(scorer.window),
                 "grid": _scores(case.known.front, ref, scorer)}  # type: ignore[attr-defined]
    out["PA_predicted"] = [_scores(r.front, ref, scorer) for r in case.pa]  # type: ignore[attr-defined]
    out["PA_resimulated"] = [_scores(_pv(P, v), ref, scorer) for _, P, v in cref.pa_resimulated]
    out["AS"] = [_scores(r.front, ref, scorer) for r in case.as_runs]  # type: ignore[attr-defined]
    if cref.kinematic is not None:
        out["kinematic_reference"] = _scores(cref.kinematic.front, ref, scorer)
    return out


def _log_generations(evaluations: list[int], count: int = 80) -> np.ndarray:
    """Indices of about ``count`` log-spaced generations, and of the report's budget's."""
    n = len(evaluations)
    picks = np.round(np.geomspace(1, n, count)).astype(int) - 1
    at_report = np.flatnonzero(np.asarray(evaluations) == REPORT_BUDGET)
    return np.unique(np.concatenate([picks, at_report[:1]]))


def _budget(cref: CaseReference) -> dict:
    scorer = ReferenceScorer(cref.kinematic.front)
    metrics = ("igd_plus", "hv_ratio", "excess_median_pct", "excess_p95_pct", "epsilon")
    grids = []
    for g in cref.budget["grids"]:
        m = dataclasses.asdict(scorer(_pv(g["front"]["power"], g["front"]["speed"])))
        pa = [dataclasses.asdict(scorer(_pv(p["power"], p["speed"]))) for p in g["pa"]]
        grids.append({"nodes": g["nodes"], "evaluations": g["evaluations"], "metrics": m,
                      "pa": pa})
    nsga = cref.budget["nsga2"]
    gens = _log_generations(nsga["evaluations"])
    evals = np.asarray(nsga["evaluations"])[gens]
    values = {k: np.full((len(nsga["fronts"]), len(gens)), np.nan) for k in metrics}
    for s, history in enumerate(nsga["fronts"]):
        for j, g in enumerate(gens):
            front = _pv(*history[g])
            if len(front):
                m = scorer(front)
                for k in metrics:
                    values[k][s, j] = getattr(m, k)

    def points(k: str) -> list:
        return [dataclasses.asdict(p) for p in budget_mod.curve(evals, values[k])]

    def grid_curve(key: str, k: str) -> list:
        rows = []
        for g in grids:
            vals = [g["metrics"][k]] if key == "grid" else [p[k] for p in g["pa"]]
            rows.extend(dataclasses.asdict(p) for p in budget_mod.curve(
                np.array([g["evaluations"]]), np.array(vals, dtype=float)[:, None]))
        return rows

    at9000 = [g for g in grids if g["evaluations"] == 9000]
    match = (budget_mod.evaluations_to_match(evals, values[HEADLINE],
                                              at9000[0]["metrics"][HEADLINE])
             if at9000 else None)
    return {"metric": HEADLINE, "model": "kinematic", "grid": grid_curve("grid", HEADLINE),
            "as": points(HEADLINE), "pa": grid_curve("pa", HEADLINE),
            "as_to_match_grid9000": match,
            "grid9000": at9000[0]["metrics"] if at9000 else None,
            "other_metrics": {k: {"grid": grid_curve("grid", k), "as": points(k),
                                  "pa": grid_curve("pa", k)} for k in metrics if k != HEADLINE},
            "nsga2": {"seeds": nsga["seeds"], "pop_size": int(evals[0]) if len(evals) else None,
                      "generations": len(nsga["evaluations"])}}


def _first_settled(values: list[float], tol: float) -> int | None:
    for k in range(1, len(values)):
        prev, cur = values[k - 1], values[k]
        if np.isfinite(prev) and np.isfinite(cur) and prev > 0 and abs(cur - prev) / prev < tol:
            return k + 1
    return None


def _study(config: object, case: object, cref: CaseReference) -> dict:
    scorer = ReferenceScorer(cref.model.front)
    known = case.known.front  # type: ignore[attr-defined]
    ref_point = default_ref_point(known)
    rows = []
    for c in cref.study["cycles"]:
        fronts = [_pv(P, v) for P, v in c["fronts"]]
        mse_grid = [front_metrics(f, known, ref_point=ref_point).mse for f in fronts]
        mse_ref = [front_metrics(f, cref.model.front,
                                 ref_point=default_ref_point(cref.model.front)).mse for f in fronts]
        igd = [scorer(f).igd_plus for f in fronts]
        rows.append({"cycle": c["cycle"], "pop_size": c["pop_size"], "n_gen": c["n_gen"],
                     "evaluations": c["evaluations"],
                     **{f"{name}_{q}": float(np.nanpercentile(vals, p))
                        for name, vals in (("mse_grid", mse_grid), ("mse_reference", mse_ref),
                                           ("igd_plus", igd))
                        for q, p in (("q25", 25), ("median", 50), ("q75", 75))},
                     "mse_grid_per_seed": mse_grid, "igd_plus_per_seed": igd})
    tol = config.study_tol  # type: ignore[attr-defined]
    final = rows[-1]
    within = [r["cycle"] for r in rows if r["igd_plus_median"] <= final["igd_plus_q75"]]
    report_cycle = 4  # 48 x 80 = 4 x (12, 20)
    return {"seeds": cref.study["seeds"], "cycles": rows,
            "stop_median_mse_grid": _first_settled([r["mse_grid_median"] for r in rows], tol),
            "stop_median_igd_plus": _first_settled([r["igd_plus_median"] for r in rows], tol),
            "first_cycle_within_final_iqr": within[0] if within else None,
            "report_cycle_supported": bool(within and within[0] <= report_cycle)}


def _omega(cref: CaseReference, rtol: float = 1e-3) -> dict:
    o = cref.omega
    omegas = np.asarray(o["omegas"])
    rows = []
    for i, target in enumerate(o["speeds"]):
        P = np.asarray(o["power"][i], dtype=float)
        v = np.asarray(o["speed"][i], dtype=float)
        ok = np.isfinite(P) & (np.abs(v / target - 1.0) <= rtol)
        row: dict = {"speed": float(target), "feasible": int(ok.sum())}
        if ok.any():
            best = int(np.flatnonzero(ok)[np.argmin(P[ok])])
            row.update(omega_opt=float(omegas[best]), power_opt=float(P[best]),
                       alpha_opt_deg=float(np.degrees(o["alpha"][i][best])),
                       beta_opt_deg=float(np.degrees(o["beta"][i][best])))
            for frac in BAND_FRACTIONS:
                band = omegas[ok & (P <= (1 + frac) * P[best])]
                row[f"omega_within_{round(frac * 100)}pct"] = [float(band.min()), float(band.max())]
        rows.append(row)
    return {"model": "kinematic", "omegas": omegas.tolist(), "rows": rows,
            "power": o["power"], "speed": o["speed"]}


def _shape_at(ref: ReferenceFront, fraction: float) -> dict:
    pts = met_targets(ref)
    top = float(ref.speed.max())
    if not pts:
        return {"speed": None, "alpha_deg": None, "beta_deg": None, "omega": None}
    r = min(pts, key=lambda p: abs(p.speed - fraction * top))
    return {"speed": r.speed, "alpha_deg": float(np.degrees(r.x[0])),
            "beta_deg": float(np.degrees(r.x[1])), "omega": float(r.x[2])}


def _robots(config: object, robots: Mapping) -> dict:
    bounds = config.grid.extent.omega  # type: ignore[attr-defined]
    out: dict = {}
    for f, by_n in robots.items():
        rows = []
        for n, ref in sorted(by_n.items()):
            top = float(ref.speed.max())
            shapes = {f"{round(100 * q)}pct": _shape_at(ref, q) for q in SHAPE_FRACTIONS}
            sl = slope(ref, bounds)
            mid = shapes["50pct"]
            found = mid["alpha_deg"] is not None
            checks = {
                "top_speed": REPORT_SPEED[0] <= top <= REPORT_SPEED[1],
                "alpha": found and REPORT_ALPHA[0] <= mid["alpha_deg"] <= REPORT_ALPHA[1],
                "beta": found and abs(mid["beta_deg"] - REPORT_BETA[f]) <= BETA_TOL,
                "slope": bool(sl.get("contains_report", False)),
            }
            rows.append({"n_links": n, "top_speed": top, "shapes": shapes, "slope": sl,
                         "consistent": checks, "all_consistent": all(checks.values()),
                         "converged": ref.converged})
        out[f] = rows
    return out


def summarise_reference(config: object, cases: Mapping, references: Mapping[str, CaseReference],
                        robots: Mapping) -> dict:
    """The reference stages' numbers, JSON-ready (see the module docstring).

    Returns:
        ``{"cases": {friction: {"reference", "table1_reference", "budget",
        "study_reference", "omega"}}, "robots": {friction: [rows by n]}}`` (the last three
        and the robots only when the studies ran); the pipeline
        merges each case's entries into its ``summary["cases"][friction]``.
    """
    bounds = config.grid.extent.omega  # type: ignore[attr-defined]
    out: dict = {"cases": {}, "robots": _robots(config, robots) if robots else {}}
    for f, cref in references.items():
        case = cases[f]
        model = reference_record(cref.model, bounds)
        reference: dict = {"slope": model["slope"], "model": model}
        if cref.kinematic is not None:
            kin_vs_model = ReferenceScorer(cref.model.front)(cref.kinematic.front)
            reference.update(kinematic=reference_record(cref.kinematic, bounds),
                             kinematic_vs_model=dataclasses.asdict(kin_vs_model))
        entries = {"reference": reference, "table1_reference": _table1(case, cref)}
        if cref.budget:  # the studies ran (ReferenceSettings.studies)
            entries.update(budget=_budget(cref), study_reference=_study(config, case, cref),
                           omega=_omega(cref))
        out["cases"][f] = entries
    return out
