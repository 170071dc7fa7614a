"""Running the reference stages, and what their data show (the ``reference`` summary).

:func:`reference_stages` runs the stages of :mod:`snakemj.pipeline.reference_study` for every case;
:func:`summarise_reference` turns them into the JSON-ready numbers the report quotes:

* ``reference``: each reference front, how it converged, its own dense optimality check,
  and the slope d(omega)/d(v_x) by two definitions (the whole front, bounds included, and
  its interior), each over several speed ranges, and the local slope along the front;
* ``table1``: every front of the run (grid, PA as predicted and re-simulated, AS) against
  the reference: the report's MSE, DI, S beside IGD+, epsilon, hypervolume ratio and power
  excess (:mod:`snakemj.study.indicators`);
* ``budget``: error against simulations for grids, NSGA-II (read by its population and
  by its archive) and PA, for IGD+, GD+, the median power excess and the hypervolume
  ratio; the simulations NSGA-II needs to match the report's 9000-gait grid per readout
  and metric; what K points on the reference can reach at best; NSGA-II at equal budgets
  with different populations;
* ``study``: the parametrization study over seeds, against the grid and the reference;
* ``omega``: the optimal omega at fixed speeds and the omega ranges within 1 % and 2 %;
* ``robots``: top speed, optimal shape and slope for other numbers of links.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping

import numpy as np

from snakemj.pipeline.budget_stages import budget_stage
from snakemj.pipeline.reference_study import (
    StageContext,
    kinematic_reference,
    model_reference,
    omega_stage,
    robot_stages,
    simulate_points,
    study_stage,
)
from snakemj.study import budget as budget_mod
from snakemj.study.indicators import ReferenceScorer, point_floor
from snakemj.study.lockstep import BatchObjective
from snakemj.study.metrics import default_ref_point, front_metrics
from snakemj.study.pareto import front_from, front_slope
from snakemj.study.reference import ReferenceFront, RefineSettings, search_moves

HEADLINE = "igd_plus"  # the budget study's error: IGD+ against the kinematic reference
# The budget study's metrics and whether more is better; GD+ and the excess measure
# convergence alone, IGD+ and the hypervolume also the number and spread of points.
BUDGET_METRICS = {"igd_plus": False, "gd_plus": False, "excess_median_pct": False,
                  "hv_ratio": True}
SUMMARY_KEYS = {"igd_plus": "igd_plus", "gd_plus": "gd_plus",
                "excess_median_pct": "excess_median", "hv_ratio": "hv_ratio"}
BAND_FRACTIONS = (0.01, 0.02)  # omega ranges whose best power is within 1 % and 2 %
BOUND_TOL = 0.01  # rad/s: a reference point this close to an omega bound is on it
# Speed ranges (fractions of the top speed) over which the slope is fitted.
SLOPE_RANGES = ((0.05, 1.0), (0.05, 0.5), (0.25, 0.75), (0.5, 1.0), (0.1, 0.9), (0.25, 1.0))
LOCAL_SPAN = 0.1  # the local slope's window: +- this fraction of the top speed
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
    """The front's optimal points (searches of the last pass and of the densification that
    met their target speed), sorted by speed."""
    return ref.optima(rtol)


def _fit(w: np.ndarray, v: np.ndarray) -> float | None:
    if np.unique(v).size < 3:
        return None
    k = front_slope(w, v)
    return 0.0 if abs(k) < 1e-12 else k  # every point on one omega bound


def _definition(w: np.ndarray, v: np.ndarray, top: float, keep: np.ndarray) -> dict:
    """One definition's slope over the whole window and over each of SLOPE_RANGES."""
    rows = []
    for lo, hi in SLOPE_RANGES:
        m = keep & (v >= lo * top) & (v <= hi * top)
        rows.append({"range": [lo, hi], "n_points": int(m.sum()), "value": _fit(w[m], v[m])})
    values = [r["value"] for r in rows if r["value"] is not None]
    whole = rows[0]
    spread = [min(values), max(values)] if values else [None, None]
    return {"value": whole["value"], "n_points": whole["n_points"],
            "speed_range": [float(v[keep].min()), float(v[keep].max())] if keep.any()
            else [None, None], "by_range": rows, "spread": spread,
            "fits_report": bool(values and spread[0] <= REPORT_SLOPE <= spread[1])}


def local_slope(w: np.ndarray, v: np.ndarray, top: float, n: int = 40) -> dict:
    """d(omega)/d(v_x) along the front: least squares within +- LOCAL_SPAN of the top speed
    around ``n`` speeds, the front's optimal points (bounds included)."""
    centres = np.linspace(LOCAL_SPAN * top, (1 - LOCAL_SPAN) * top, n)
    slopes = []
    for c in centres:
        m = np.abs(v - c) <= LOCAL_SPAN * top
        slopes.append(_fit(w[m], v[m]) if m.sum() >= 3 else None)
    return {"speed": centres.tolist(), "slope": slopes}


def slope(ref: ReferenceFront, omega_bounds: tuple[float, float]) -> dict:
    """d(omega)/d(v_x) on a reference front's optimal points, by two definitions.

    ``whole``: every optimal point from 5 % of the top speed up (as the report fits its
    fronts, points on omega's bounds included); ``interior``: those whose omega lies more
    than BOUND_TOL inside its bounds (points on a bound follow the bound, not the
    optimum). Each is fitted over the whole range and over each of SLOPE_RANGES; the
    spread of those fits says how much the value depends on the range, and 0.85 "fits" a
    definition when it lies within that spread. ``local`` is the slope along the front.
    The points are deterministic optima, so there is no sampling error to put an interval on.
    """
    pts = met_targets(ref)
    lo, hi = omega_bounds
    out: dict = {"interior_rule": f"optimal points with omega in ({lo + BOUND_TOL:g}, "
                                  f"{hi - BOUND_TOL:g}) rad/s"}
    if len(pts) < 3:
        empty = {"value": None, "n_points": len(pts), "spread": [None, None],
                 "fits_report": False, "by_range": []}
        return {**out, "whole": empty, "interior": empty, "n_on_bounds": 0, "local": {}}
    w = np.array([r.x[2] for r in pts])
    v = np.array([r.speed for r in pts])
    top = float(ref.speed.max())
    window = v >= 0.05 * top
    inner = window & (w > lo + BOUND_TOL) & (w < hi - BOUND_TOL)
    whole, interior = _definition(w, v, top, window), _definition(w, v, top, inner)
    out.update(whole=whole, interior=interior, n_on_bounds=int((window & ~inner).sum()),
               local=local_slope(w[window], v[window], top))
    return out


def reference_record(ref: ReferenceFront, bounds: tuple[float, float]) -> dict:
    return {"points": int(len(ref.power)), "top_speed": float(ref.speed.max()),
            "top_power": float(ref.power[np.argmax(ref.speed)]),
            "targets": int(len(ref.targets)), "targets_met": len(met_targets(ref)),
            "passes": len(ref.passes), "moves": list(ref.moves),
            "search_moves": [search_moves(a, b, RefineSettings.speed_rtol)
                             for a, b in zip(ref.passes, ref.passes[1:])],
            "converged": ref.converged, "n_simulated": ref.n_simulated,
            "optimal_points": len(met_targets(ref)), "dense_searches": len(ref.dense),
            "optimal_omega": {"speed": [r.speed for r in met_targets(ref)],
                              "omega": [float(r.x[2]) for r in met_targets(ref)]},
            "checks": [dict(c) for c in ref.checks], "optimality": ref.optimality,
            "slope": slope(ref, bounds)}


def _table1(case: object, cref: CaseReference) -> dict:
    ref = cref.model
    scorer = ReferenceScorer(ref.front)
    out: dict = {"window": dataclasses.asdict(scorer.window),
                 "grid": _scores(case.known.front, ref, scorer)}  # type: ignore[attr-defined]
    out["PA_predicted"] = [_scores(r.front, ref, scorer) for r in case.pa]  # type: ignore[attr-defined]
    out["PA_resimulated"] = [_scores(_pv(P, v), ref, scorer) for _, P, v in cref.pa_resimulated]
    out["AS"] = [_scores(r.front, ref, scorer) for r in case.as_runs]  # type: ignore[attr-defined]
    out["AS_archive"] = [_scores(a.front, ref, scorer) for a in case.as_archives]  # type: ignore[attr-defined]
    if cref.kinematic is not None:
        out["kinematic_reference"] = _scores(cref.kinematic.front, ref, scorer)
    return out


def _log_generations(evaluations: list[int], count: int = 80) -> np.ndarray:
    """Indices of about ``count`` log-spaced generations, and of the report's budget's."""
    n = len(evaluations)
    picks = np.round(np.geomspace(1, n, count)).astype(int) - 1
    at_report = np.flatnonzero(np.asarray(evaluations) == REPORT_BUDGET)
    return np.unique(np.concatenate([picks, at_report[:1]]))


def _readout_fronts(nsga: Mapping, seed: int, gens: np.ndarray) -> dict[str, list[np.ndarray]]:
    """A run's fronts at the generations ``gens``: its population's, and its archive's (the
    non-dominated set of every gait it simulated up to that generation)."""
    fronts: dict[str, list[np.ndarray]] = {"population": [], "archive": []}
    archive = np.zeros((0, 2))
    wanted = set(int(g) for g in gens)
    for g, (P, v) in enumerate(nsga["simulated"][seed]):
        archive = budget_mod.archive_front([archive, np.column_stack([P, v])])
        if g in wanted:
            fronts["population"].append(_pv(*nsga["fronts"][seed][g]))
            fronts["archive"].append(archive)
    return fronts


def _metric_values(scorer: ReferenceScorer, front: np.ndarray) -> dict[str, float]:
    if not len(front):
        return {k: np.nan for k in BUDGET_METRICS}
    m = scorer(front)
    return {k: float(getattr(m, k)) for k in BUDGET_METRICS}


def _match(evals: np.ndarray, values: np.ndarray, target: float, higher: bool) -> dict:
    sign = -1.0 if higher else 1.0  # evaluations_to_match wants "lower is better"
    if target is None or not np.isfinite(target):
        return {"evaluations": None, "ci": [None, None], "reached_share": 0.0}
    return budget_mod.evaluations_to_match(evals, sign * values, sign * target)


def _sweep(scorer: ReferenceScorer, sweep: list) -> list[dict]:
    rows = []
    for stage in sweep:
        per = {r: {k: [] for k in BUDGET_METRICS} for r in budget_mod.READOUTS}
        for run in stage["runs"]:
            for r in budget_mod.READOUTS:
                for k, x in _metric_values(scorer, _pv(*run[r])).items():
                    per[r][k].append(x)
        row = {"pop_size": stage["pop_size"], "n_gen": stage["n_gen"],
               "evaluations": stage["runs"][0]["evaluations"], "seeds": len(stage["runs"])}
        for r in budget_mod.READOUTS:
            row[r] = {SUMMARY_KEYS[k]: float(np.nanmedian(v)) for k, v in per[r].items()}
            row[f"{r}_iqr"] = {SUMMARY_KEYS[k]: [float(np.nanpercentile(v, 25)),
                                                 float(np.nanpercentile(v, 75))]
                               for k, v in per[r].items()}
        rows.append(row)
    return rows


def _budget(cref: CaseReference) -> dict:
    scorer = ReferenceScorer(cref.kinematic.front)
    grids = []
    for g in cref.budget["grids"]:
        m = dataclasses.asdict(scorer(_pv(g["front"]["power"], g["front"]["speed"])))
        pa = [dataclasses.asdict(scorer(_pv(p["power"], p["speed"]))) for p in g["pa"]]
        grids.append({"nodes": g["nodes"], "evaluations": g["evaluations"], "metrics": m,
                      "pa": pa})
    nsga = cref.budget["nsga2"]
    gens = _log_generations(nsga["evaluations"])
    evals = np.asarray(nsga["evaluations"])[gens]
    values = {r: {k: np.full((len(nsga["fronts"]), len(gens)), np.nan) for k in BUDGET_METRICS}
              for r in budget_mod.READOUTS}
    for s in range(len(nsga["fronts"])):
        for r, fronts in _readout_fronts(nsga, s, gens).items():
            for j, front in enumerate(fronts):
                for k, x in _metric_values(scorer, front).items():
                    values[r][k][s, j] = x

    def points(r: str, k: str) -> list:
        return [dataclasses.asdict(p) for p in budget_mod.curve(evals, values[r][k])]

    def grid_curve(key: str, k: str) -> list:
        rows = []
        for g in grids:
            vals = [g["metrics"][k]] if key == "grid" else [p[k] for p in g["pa"]]
            rows.extend(dataclasses.asdict(p) for p in budget_mod.curve(
                np.array([g["evaluations"]]), np.array(vals, dtype=float)[:, None]))
        return rows

    at9000 = [g for g in grids if g["evaluations"] == 9000]
    grid9000 = at9000[0]["metrics"] if at9000 else None
    match = {r: {SUMMARY_KEYS[k]: _match(evals, values[r][k],
                                         grid9000[k] if grid9000 else None, higher)
                 for k, higher in BUDGET_METRICS.items()} for r in budget_mod.READOUTS}
    k_grid = int(grid9000["n_inside"]) if grid9000 else None
    floors = {"48": point_floor(scorer, 48)}
    if k_grid:
        floors["grid"] = point_floor(scorer, k_grid)
    floor = {SUMMARY_KEYS[k]: {n: f[k] for n, f in floors.items()} for k in BUDGET_METRICS}
    return {"metric": HEADLINE, "model": "kinematic", "grid": grid_curve("grid", HEADLINE),
            "as": points("population", HEADLINE), "as_archive": points("archive", HEADLINE),
            "pa": grid_curve("pa", HEADLINE),
            "as_to_match_grid9000": match["population"][SUMMARY_KEYS[HEADLINE]],
            "match_grid9000": match, "floor": floor,
            "floor_points": {"48": 48, "grid": k_grid},
            "grid9000": grid9000,
            "other_metrics": {k: {"grid": grid_curve("grid", k), "as": points("population", k),
                                  "as_archive": points("archive", k), "pa": grid_curve("pa", k)}
                              for k in BUDGET_METRICS if k != HEADLINE},
            "population_sweep": _sweep(scorer, cref.budget.get("sweep", [])),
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
                "slope": bool(sl["whole"].get("fits_report", False)),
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
        backend = config.backend  # type: ignore[attr-defined]
        reference: dict = {"slope": {**model["slope"], "model": backend},
                           "optimality": model["optimality"], "model": model}
        if cref.kinematic is not None:
            kin_vs_model = ReferenceScorer(cref.model.front)(cref.kinematic.front)
            kin = reference_record(cref.kinematic, bounds)
            reference.update(kinematic=kin, kinematic_vs_model=dataclasses.asdict(kin_vs_model))
            # The slope needs optimal points, not merely points within 0.2 % of optimal
            # (at fixed speed the power is flat in omega): the densified perfect-tracking
            # front has a search at every 1 % in speed, the model's front at its targets.
            if kin["optimal_points"] > model["optimal_points"]:
                reference["slope"] = {**kin["slope"], "model": "kinematic"}
        entries = {"reference": reference, "table1_reference": _table1(case, cref)}
        if cref.budget:  # the studies ran (ReferenceSettings.studies)
            entries.update(budget=_budget(cref), study_reference=_study(config, case, cref),
                           omega=_omega(cref))
        out["cases"][f] = entries
    return out
