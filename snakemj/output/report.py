"""The one writer of the reproduction: figures, CSV tables, ``summary.json`` and ``report.md``.

:func:`write_report` takes the data returned by :func:`snakemj.pipeline.reproduce.reproduce` and
writes, into the output folder (every file atomically):

* ``figures/*.png``: the report's figs. 4-13, the seed spread and the backend comparison;
* ``fronts/*.csv``: every front (alpha deg, beta deg, omega rad/s, power W, speed m/s);
* ``table1.csv``: Table 1 (MSE, DI, S, plus hypervolume and IGD) beside the report's;
* ``study.csv``: the parametrization cycles;
* ``summary.json``: slopes, alpha and beta ranges, chosen population and generations,
  evaluation counts, metrics, wall time per stage;
* ``report.md``: every number beside the report's, with a sentence where they differ.

Heavy caches stay in ``<out>/cache`` (written by the pipeline, not here).
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from snakemj.engine.setup import Setup
from snakemj.files import atomic_write_bytes, atomic_write_text
from snakemj.output import (
    plots,
    plots_coulomb,
    plots_reference,
    report_coulomb,
    report_reference,
)
from snakemj.output.report_reference import fmt as _fmt
from snakemj.output.tables import write_grid_csv
from snakemj.pipeline.reproduce import REPORT, ReproduceResult

SLOPE_RTOL = 0.05  # relative difference of a slope counted as agreement
ANGLE_TOL_DEG = 5.0  # alpha and beta within this many degrees count as agreement
SUMMARY_KEYS = ("config", "versions", "report", "cases", "wall_time_s", "machine",
                "machine_when_computed", "outputs")


def write_report(result: ReproduceResult, out_dir: str | os.PathLike, *, dpi: int = 110
                 ) -> dict[str, Path]:
    """Write every output of a reproduction into ``out_dir``.

    Args:
        result: The pipeline's data.
        out_dir: Output folder (created if missing).
        dpi: Resolution of the PNG figures, dots per inch.

    Returns:
        The written files keyed by a short name (figure stems, ``table1``, ``summary``...).

    Raises:
        OSError: if the folder is not writable.
    """
    out = Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    (out / "fronts").mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    t0 = time.perf_counter()
    for stem, fig in plots.all_figures(result.cases,
                                       compare_backend=result.config.compare_backend).items():
        written[stem] = _save_figure(fig, out / "figures" / f"{stem}.png", dpi)
    if result.references:
        for stem, fig in plots_reference.all_figures(result.summary, result.cases,
                                                     result.references).items():
            written[stem] = _save_figure(fig, out / "figures" / f"{stem}.png", dpi)
    if result.coulomb:
        for stem, fig in plots_coulomb.all_figures(result.summary, result.references,
                                               result.coulomb).items():
            written[stem] = _save_figure(fig, out / "figures" / f"{stem}.png", dpi)
    t_fig = time.perf_counter() - t0
    written.update(_write_fronts(result, out / "fronts"))
    written.update(_write_grids(result, out / "grids"))
    if result.references:
        written.update(report_reference.write_tables(result, out, _write_csv, _front_rows))
        written.update(report_coulomb.write_tables(result.summary, out, _write_csv))
    written["table1"] = _write_csv(out / "table1.csv", *_table1_rows(result))
    written["study"] = _write_csv(out / "study.csv", *_study_rows(result))
    summary = dict(result.summary)
    summary["wall_time_s"] = dict(summary.get("wall_time_s", {}))
    summary["wall_time_s"]["write_figures"] = {"seconds": t_fig, "computed_seconds": t_fig,
                                               "cached": False}
    summary["outputs"] = {k: str(p.relative_to(out)) for k, p in written.items()}
    summary["outputs"]["report"] = "report.md"
    summary["outputs"]["cache_dir"] = str(result.cache_dir)
    written["summary"] = out / "summary.json"
    atomic_write_text(written["summary"], json.dumps(_finite(summary), indent=1))
    written["report"] = out / "report.md"
    atomic_write_text(written["report"], render_markdown(summary))
    return written


def _save_figure(fig: object, path: Path, dpi: int) -> Path:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi)  # type: ignore[attr-defined]
    plt.close(fig)  # type: ignore[arg-type]
    atomic_write_bytes(path, buffer.getvalue())
    return path


def _write_grids(result: ReproduceResult, folder: Path) -> dict[str, Path]:
    """Every node of every full grid of the run, in the columns of ``snakemj evaluate``."""
    folder.mkdir(parents=True, exist_ok=True)
    written = {}
    for f, case in result.cases.items():
        grids = [(result.config.backend, case.grid)]
        if case.compare_grid is not None:
            grids.append((result.config.compare_backend, case.compare_grid))
        for backend, grid in grids:
            written[f"grid_{f}_{backend}"] = write_grid_csv(grid, folder / f"{f}_grid_{backend}.csv")
    return written


def _write_csv(path: Path, header: Sequence[str], rows: Sequence[Sequence[object]]) -> Path:
    buffer = io.StringIO()
    w = csv.writer(buffer, lineterminator="\n")
    w.writerow(header)
    for row in rows:
        w.writerow(["" if v is None else (f"{v:.6g}" if isinstance(v, float) else v)
                    for v in row])
    atomic_write_text(path, buffer.getvalue())
    return path


def _front_rows(X: np.ndarray, power: np.ndarray, speed: np.ndarray) -> list[list[float]]:
    return [[float(np.degrees(x[0])), float(np.degrees(x[1])), float(x[2]), float(p), float(v)]
            for x, p, v in zip(X, power, speed, strict=True)]


def _write_fronts(result: ReproduceResult, folder: Path) -> dict[str, Path]:
    header = ("alpha_deg", "beta_deg", "omega_rad_s", "power_W", "speed_m_s")
    written = {}
    for f, case in result.cases.items():
        backend = result.config.backend
        items = [(f"{f}_grid_{backend}", case.known.X, case.known.power, case.known.speed)]
        items += [(f"{f}_pa_seed{r.seed}", r.X, r.power, r.speed) for r in case.pa]
        items += [(f"{f}_as_seed{r.seed}", r.X, r.power, r.speed) for r in case.as_runs]
        items += [(f"{f}_as_archive_seed{a.seed}", a.X, a.power, a.speed)
                  for a in case.as_archives]
        if case.compare_known is not None:
            k = case.compare_known
            items.append((f"{f}_grid_{result.config.compare_backend}", k.X, k.power, k.speed))
        for stem, X, p, v in items:
            written[f"front_{stem}"] = _write_csv(folder / f"{stem}.csv", header,
                                                  _front_rows(X, p, v))
    return written


def _table1_rows(result: ReproduceResult):
    header = ("friction", "method", "seed", "MSE_W", "DI", "S", "HV_W_m_s", "IGD", "n_points",
              "n_outside", "report_MSE_W", "report_DI", "report_S", "MSE_mean_over_seeds",
              "MSE_std_over_seeds", "n_seeds")
    rows = []
    for f, c in result.summary["cases"].items():
        for method in ("PA", "AS"):
            m = c["metrics"][method]
            t = m["table1"] or {}
            ref = REPORT["table1"].get(f, {}).get(method, (None, None, None))
            rows.append([f, method, m["seeds"][0], t.get("mse"), t.get("di"), t.get("s"),
                         t.get("hv"), t.get("igd"), t.get("n_points"), t.get("n_outside"),
                         *ref, m["spread"]["mse"]["mean"], m["spread"]["mse"]["std"],
                         m["spread"]["mse"]["n"]])
    return header, rows


def _study_rows(result: ReproduceResult):
    header = ("friction", "cycle", "pop_size", "n_gen", "mse_change_percent", "MSE_W", "DI", "S",
              "HV_W_m_s", "IGD", "n_evaluations", "converged")
    rows = []
    for f, c in result.summary["cases"].items():
        for s in c["study"]["cycles"]:
            rows.append([f, s["cycle"], s["pop_size"], s["n_gen"], s["mse_change_percent"],
                         s["mse"], s["di"], s["s"], s["hv"], s["igd"], s["n_evaluations"],
                         s["converged"]])
    return header, rows


def _finite(obj: object) -> object:
    """NaN and infinities become None, so that summary.json is strict JSON."""
    if isinstance(obj, Mapping):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def _rel(ours: float | None, theirs: float) -> float | None:
    if ours is None or not math.isfinite(ours) or theirs == 0:
        return None
    return (ours - theirs) / abs(theirs)


def render_markdown(summary: Mapping[str, object]) -> str:
    """``report.md`` from a summary dict (as written to summary.json)."""
    cfg = summary["config"]
    cases = summary["cases"]
    lines: list[str] = ["# Reproduction of 'Optimal Gait Analysis of Snake Robot Dynamics'", ""]
    if cfg["quick"]:
        lines += ["> **Quick run**: a coarse grid and small populations check the wiring only; "
                  "its numbers are not a reproduction and are expected to differ from the "
                  "report's.", ""]
    g = cfg["grid"]
    # The ground is named where it is a model of its own: on MuJoCo, or Coulomb on any backend.
    model = Setup(backend=cfg["backend"], ground=cfg["ground"])
    lines += [
        f"Actual simulation: backend `{cfg['backend']}`"
        + (f", ground `{cfg['ground']}`" if model.backend_class.simulates_scene or model.coulomb
           else "")
        + f"; robot n = {cfg['robot']['n_links']} links, m = {cfg['robot']['mass']} kg, "
        f"l = {cfg['robot']['half_length']} m, c_t = {cfg['robot']['c_t']}, "
        f"c_n = {cfg['robot']['c_n']} N s/m"
        + (f", mu_t = {cfg['robot']['mu_t']}, mu_n = {cfg['robot']['mu_n']}"
           if model.coulomb else "")
        + f"; PD gains kp = {cfg['controller']['kp']:g} N m/rad, "
        f"kd = {cfg['controller']['kd']:g} N m s/rad.",
        f"Grid: alpha step {g['alpha_step_deg']:g} deg, beta step {g['beta_step_deg']:g} deg, "
        f"omega step {g['omega_step']:g} rad/s. Surrogate: cubic `{cfg['surrogate_method']}`. "
        f"v_max = {cfg['v_max']} m/s.",
        "Versions: " + ", ".join(f"{k} {v}" for k, v in summary["versions"].items()) + ".",
        "",
        "The 'known' front of the first Table 1 is the non-dominated set of our own grid (the "
        "report's graphical method, section 4.3); the report compared with fronts taken from "
        "its literature [8, 10], which we do not have. That table repeats the report's "
        "procedure. A grid front is not converged, and MSE, DI and S are unsigned, so they "
        "count a front *better* than the grid's as error: the sections on the reference front "
        "score every front, the grid's included, against a converged front of the same model.",
        "",
    ]
    lines += report_reference.headline(summary)
    lines += _table1_md(cases)
    lines += _slopes_md(cases, cfg["grid"]["space"]["omega"])
    lines += _ranges_md(cases)
    lines += _study_md(cases)
    lines += _counts_md(cases)
    lines += _spread_md(cases)
    lines += _drift_md(cases)
    lines += _compare_md(cases, cfg)
    lines += report_reference.markdown(summary)
    lines += report_coulomb.markdown(summary)
    lines += _timing_md(summary.get("wall_time_s", {}), summary.get("machine"),
                        summary.get("machine_when_computed"))
    outputs = summary.get("outputs", {})
    figs = sorted(v for k, v in outputs.items() if str(v).startswith("figures/"))
    if figs:
        lines += ["## Figures", ""] + [f"- [{Path(p).stem}]({p})" for p in figs] + [""]
    return "\n".join(lines) + "\n"


def _table1_md(cases) -> list[str]:
    out = ["## Table 1: performance metrics against the known front", "",
           "| friction | method | MSE (W) | report | DI | report | S | report | HV (W m/s) | IGD "
           "| points in range |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    notes = []
    for f, c in cases.items():
        for method in ("PA", "AS"):
            t = c["metrics"][method]["table1"] or {}
            ref = REPORT["table1"].get(f, {}).get(method, (None, None, None))
            out.append(f"| {f} | {method} | {_fmt(t.get('mse'))} | {ref[0]} | {_fmt(t.get('di'))} "
                       f"| {ref[1]} | {_fmt(t.get('s'))} | {ref[2]} | {_fmt(t.get('hv'))} | "
                       f"{_fmt(t.get('igd'))} | {t.get('n_points')} of "
                       f"{(t.get('n_points') or 0) + (t.get('n_outside') or 0)} |")
            r = _rel(t.get("mse"), ref[0]) if ref[0] else None
            if r is not None and abs(r) > 0.1:
                notes.append(f"{f} {method}: MSE {_fmt(t.get('mse'))} W against the report's "
                             f"{ref[0]} W ({100 * r:+.0f} %).")
    out.append("")
    if notes:
        out += ["Where MSE differs: " + " ".join(notes) + " MSE is unsigned: points of a "
                "front that lie *below* the grid front (better gaits between its nodes) count as "
                "error too; how many do, and by how much, is in the reference sections below "
                "(share of points below the reference, power excess). S follows eq. 29 as "
                "written (d-bar with a square root, divided by N), so it shrinks with the "
                "number of front points N and is not comparable across different N.", ""]
    return out


def _slopes_md(cases, omega_bounds: Sequence[float]) -> list[str]:
    lo, hi = omega_bounds
    out = ["## Slope of omega against v_x along the front (figs. 7, 13)", "",
           "| friction | grid front | PA (seed 0) | report PA | AS (seed 0) | report AS | "
           "literature [8] | interior: grid / PA / AS |", "|---|---|---|---|---|---|---|---|"]
    notes = []
    for f, c in cases.items():
        s = c["slopes"]
        pa, as_ = s["PA"][0], s["AS"][0]
        rp, ra = REPORT["slope"]["PA"].get(f), REPORT["slope"]["AS"].get(f)
        i = s.get("interior", {})
        interior = " / ".join(_fmt(v) for v in (i.get("grid"), (i.get("PA") or [None])[0],
                                                (i.get("AS") or [None])[0]))
        out.append(f"| {f} | {_fmt(s['grid'])} | {_fmt(pa)} | {rp} | {_fmt(as_)} | {ra} | "
                   f"{REPORT['slope']['literature'].get(f)} | {interior} |")
        for name, ours, theirs in (("PA", pa, rp), ("AS", as_, ra)):
            r = _rel(ours, theirs) if theirs else None
            if r is not None and abs(r) > SLOPE_RTOL:
                notes.append(f"{f} {name} {_fmt(ours)} vs {theirs} ({100 * r:+.1f} %)")
    out.append("")
    out.append("The slope is d(omega)/d(v_x), (rad/s)/(m/s), fitted by least squares with v_x "
               "as the abscissa, as the report's 0.85 is. 'Interior' leaves out the front "
               "points that sit on "
               f"omega's bounds ({lo:g} or {hi:g} rad/s): beyond the speed reached at omega = "
               f"{hi:g} rad/s the front goes on by raising alpha at the bound, and below that "
               f"at {lo:g} rad/s by lowering it, which flattens a fit over the whole front. "
               "Points on the "
               "bounds (seed 0): " + "; ".join(
                   f"{f} " + ", ".join(f"{k} {v}" for k, v in
                                       c["slopes"].get("points_on_omega_bounds", {}).items())
                   for f, c in cases.items()) + ".")
    if notes:
        out.append("Slopes differing by more than 5 %: " + "; ".join(notes) + ". How well a "
                   "slope is determined at all is measured in the section on the optimal omega "
                   "(the range of omega within 1 % and 2 % of the least power at each speed, and "
                   "the slope of the reference front by two definitions over several speed "
                   "ranges); its dependence on the number of links is in the section on the "
                   "robot.")
    out.append("")
    return out


def _ranges_md(cases) -> list[str]:
    out = ["## Optimal alpha and beta along the front (figs. 5, 6, 11, 12)", "",
           "| friction | front | alpha at low omega (deg) | alpha at high omega | alpha p10-p90 "
           "| beta median (deg) | beta p10-p90 | report alpha | report beta |",
           "|---|---|---|---|---|---|---|---|---|"]
    notes = []
    for f, c in cases.items():
        ra, rb = REPORT["alpha_deg"].get(f), REPORT["beta_deg"].get(f)
        for name in ("grid", "PA", "AS"):
            r = c["ranges"][name]
            a, b = r["alpha_deg"], r["beta_deg"]
            if not a:
                continue
            out.append(f"| {f} | {name} | {_fmt(a['low_omega'], 3)} | {_fmt(a['high_omega'], 3)} "
                       f"| {_fmt(a['p10'], 3)}-{_fmt(a['p90'], 3)} | {_fmt(b['median'], 3)} | "
                       f"{_fmt(b['p10'], 3)}-{_fmt(b['p90'], 3)} | {ra[0]:g}-{ra[1]:g} | "
                       f"~{rb[0]:g} |")
            if name == "PA":
                da = max(abs(a["low_omega"] - ra[0]), abs(a["high_omega"] - ra[1]))
                db = abs(b["median"] - rb[0])
                if da > ANGLE_TOL_DEG or db > ANGLE_TOL_DEG:
                    notes.append(f"{f}: alpha {a['low_omega']:.0f}-{a['high_omega']:.0f} deg "
                                 f"and beta ~{b['median']:.0f} deg against the report's "
                                 f"{ra[0]:g}-{ra[1]:g} and ~{rb[0]:g}")
    out.append("")
    out.append("'low' and 'high' omega are medians over the quarter of the front's omega "
               "range at each end; the report reads its ranges off figs. 5 and 6.")
    if notes:
        out.append("Differences over 5 deg: " + "; ".join(notes) + ". The medians weight the "
                   "low-speed end, where the grid's front has most of its points; the optimal "
                   "shape at fixed speeds and its dependence on the number of links (which the "
                   "report does not state) are measured in the sections on the reference front "
                   "and on the robot.")
    out.append("")
    return out


def _study_md(cases) -> list[str]:
    rep = REPORT["study"]
    out = ["## Parametrization study (section 5.3, figs. 8, 9)", "",
           "| friction | cycles | converged | population | generations | report |",
           "|---|---|---|---|---|---|"]
    notes = []
    for f, c in cases.items():
        s = c["study"]
        out.append(f"| {f} | {s['n_cycles']} | {s['converged']} | {s['pop_size']} | "
                   f"{s['n_gen']} | {rep['cycles']} cycles, {rep['pop_size']} x {rep['n_gen']} |")
        if s["pop_size"] != rep["pop_size"] or s["n_gen"] != rep["n_gen"]:
            notes.append(f"{f} stops at cycle {s['n_cycles']} ({s['pop_size']} x {s['n_gen']})")
    out.append("")
    if notes:
        out.append("Where the study stops elsewhere: " + "; ".join(notes) + ". The rule "
                   "compares MSE of consecutive cycles of single NSGA-II runs; the spread of MSE "
                   "over seeds at each cycle is measured in the study over seeds below.")
        out.append("")
    as_set = next(iter(cases.values()))["as_settings"]
    out.append(f"NSGA-II on the simulation used population {as_set['pop_size']} and "
               f"{as_set['n_gen']} generations"
               + (" (the study's result)." if as_set["from_study"] else
                  " (the report's 48 and 80 unless overridden)."))
    out.append("")
    return out


def _counts_md(cases) -> list[str]:
    rep = REPORT["evaluations"]
    out = ["## Evaluation counts", "", "| friction | grid gaits | report | AS gaits per seed | "
           "report | distinct gaits simulated (all AS seeds) |", "|---|---|---|---|---|---|"]
    for f, c in cases.items():
        e = c["evaluations"]
        out.append(f"| {f} | {e['grid']} | {rep['grid']} | {e['AS_per_seed'][0]} | {rep['AS']} | "
                   f"{e['AS_simulated_distinct']} |")
    out += ["", "AS counts are gaits passed to the simulation (population x generations); "
            "pymoo's duplicate elimination keeps every generation full.", ""]
    return out


def _spread_md(cases) -> list[str]:
    out = ["## Spread over seeds (beyond the report)", "",
           "| friction | method | seeds | MSE mean +- std (W) | HV mean +- std | slope mean +- "
           "std |", "|---|---|---|---|---|---|"]
    for f, c in cases.items():
        for method in ("PA", "AS"):
            m = c["metrics"][method]["spread"]
            s = c["slopes"]["spread"][method]
            out.append(f"| {f} | {method} | {m['mse']['n']} | {_fmt(m['mse']['mean'])} +- "
                       f"{_fmt(m['mse']['std'])} | {_fmt(m['hv']['mean'])} +- "
                       f"{_fmt(m['hv']['std'])} | {_fmt(s['mean'])} +- {_fmt(s['std'])} |")
    out += ["", "The report shows one seed and states that other seeds 'do not vary much'.", ""]
    return out


def _drift_md(cases) -> list[str]:
    out = ["## Lateral drift (beyond the report)", "",
           "| friction | median lateral/forward speed over the grid | max along the front | "
           "mirror mismatch/speed, median over the grid | max |",
           "|---|---|---|---|---|"]
    for f, c in cases.items():
        d = c["drift"]
        out.append(f"| {f} | {_fmt(d['grid_median_lateral_over_speed'])} | "
                   f"{_fmt(d['front_max_lateral_over_speed'])} | "
                   f"{_fmt(d.get('grid_median_mirror_error'))} | "
                   f"{_fmt(d.get('grid_max_mirror_error'))} |")
    out += ["", "Speed is |CoM displacement| per cycle along the mean heading; the lateral part "
            "is the component normal to it, measured by the whole-cycle window. The default "
            "half-cycle window does not measure it (it vanishes on the mirror-symmetric orbit; "
            "'n/a'); its steady test's mismatch between the body velocity at the half's start and "
            "the mirror image of its end, over the speed, measures the departure from that "
            "symmetry. Gaits slower than 5 % of the top speed are left out (the ratios are "
            "meaningless near v = 0).", ""]
    return out


def _compare_md(cases, cfg) -> list[str]:
    if not all("compare" in c for c in cases.values()):
        return []
    backend = cfg["compare_backend"]
    out = [f"## MuJoCo against the `{backend}` model on the same grid (beyond the report)", "",
           "| friction | front points | slope | MSE of its front vs MuJoCo's (W) | node power "
           "rel. diff median / max | node speed rel. diff median / max |",
           "|---|---|---|---|---|---|"]
    for f, c in cases.items():
        k = c["compare"]
        out.append(f"| {f} | {k['front_points']} | {_fmt(k['slope'])} | "
                   f"{_fmt(k['metrics_vs_mujoco_front']['mse'])} | "
                   f"{_fmt(k['node_power_rel_diff']['median'])} / "
                   f"{_fmt(k['node_power_rel_diff']['max'])} | "
                   f"{_fmt(k['node_speed_rel_diff']['median'])} / "
                   f"{_fmt(k['node_speed_rel_diff']['max'])} |")
    what = {"analytic": "the report's eq. 4 integrated directly under the same PD controller",
            "kinematic": "perfect joint tracking (the PD limit), not a closed-loop simulation",
            "mujoco": "MuJoCo again"}.get(backend, backend)
    out += ["", f"`{backend}` is {what}. Speed differences are relative to max(|v|, 1 mm/s).", ""]
    return out


def _timing_md(timings: Mapping[str, Mapping[str, object]],
               machine: Mapping[str, object] | None = None,
               computed: Mapping[str, object] | None = None) -> list[str]:
    if not timings:
        return []
    out = ["## Wall time per stage", "", "| stage | this run (s) | when computed (s) | cached |",
           "|---|---|---|---|"]
    for name, t in timings.items():
        out.append(f"| {name} | {t['seconds']:.2f} | {t['computed_seconds']:.2f} | "
                   f"{t['cached']} |")
    out.append("")
    if machine:
        out += [_machine_sentence("This run", machine), ""]
    if computed and computed.get("wall_s") != (machine or {}).get("wall_s"):
        n = len(computed.get("stages", ()))
        out += [_machine_sentence(f"The last run that computed stages ({n} of them)", computed), ""]
    return out


def _machine_sentence(who: str, m: Mapping[str, object]) -> str:
    steal = m.get("steal_share")
    return (f"{who} used {m['cpu_s']:.0f} CPU s in {m['wall_s']:.0f} s of wall time "
            f"({m['cores_used']:.2f} of {m['cpus']} cores on average)"
            + ("" if steal is None else f"; the hypervisor stole {100 * steal:.0f} % of the "
               "machine's CPU time meanwhile (time the vCPUs were ready but not run)") + ".")
