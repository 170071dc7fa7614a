"""The reference-front part of the reproduction's outputs: CSV files and report sections.

Called by :func:`snakemj.output.report.write_report`; writes, beside the other outputs:

* ``fronts/{case}_reference.csv`` (the run's model) and ``fronts/{case}_reference_kinematic.csv``,
  in the columns of every front file;
* ``table1_reference.csv``: every front of the run scored against the reference;
* ``budget.csv``: front error against simulations for grids, NSGA-II and PA;
* ``omega_profile.csv``, ``robots.csv``, and the figures of :mod:`snakemj.output.plots_reference`;

and renders the report's sections on them (:func:`markdown`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

FRONT_HEADER = ("alpha_deg", "beta_deg", "omega_rad_s", "power_W", "speed_m_s")
METHOD_NAMES = {"grid": "grid", "as": "nsga2_population", "as_archive": "nsga2_archive",
                "pa": "pa"}
METRIC_LABELS = {"igd_plus": "IGD+", "gd_plus": "GD+", "excess_median": "median excess",
                 "hv_ratio": "HV ratio"}
METRIC_COLUMNS = ("mse", "di", "s", "igd_plus", "gd_plus", "epsilon", "hv_ratio", "excess_median_pct",
                  "excess_p95_pct", "share_below", "share_above", "n_inside")


def fmt(v: object, digits: int = 4) -> str:
    """A number for report.md: 4 significant digits, 'n/a' for None and non-finite values."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    if isinstance(v, float):
        return f"{v:.{digits}g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.3e}"
    return str(v)


def _pct(v: object) -> str:
    return "n/a" if v is None else f"{100 * float(v):.0f} %"


def _pc(v: object) -> str:
    """A value already in %, to 0.01 %."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "n/a"
    return f"{float(v):.2f} %"


def _cycle(k: object) -> str:
    return "never" if k is None else f"cycle {k}"


def write_tables(result: object, out: Path, write_csv: Callable, front_rows: Callable
                 ) -> dict[str, Path]:
    """Write the reference analysis's CSV files; returns them keyed by a short name."""
    written: dict[str, Path] = {}
    for f, ref in result.references.items():  # type: ignore[attr-defined]
        fronts = [(f"{f}_reference", ref.model)]
        if ref.kinematic is not None:
            fronts.append((f"{f}_reference_kinematic", ref.kinematic))
        for stem, front in fronts:
            written[f"front_{stem}"] = write_csv(out / "fronts" / f"{stem}.csv", FRONT_HEADER,
                                                 front_rows(front.X, front.power, front.speed))
    cases = result.summary["cases"]  # type: ignore[attr-defined]
    written["table1_reference"] = write_csv(out / "table1_reference.csv", *_table1_rows(cases))
    studied = {f: c for f, c in cases.items() if c.get("budget")}
    if studied:
        written["budget_csv"] = write_csv(out / "budget.csv", *_budget_rows(studied))
        written["omega_profile_csv"] = write_csv(out / "omega_profile.csv",
                                                 *_omega_rows(studied))
    robots = result.summary.get("robots") or {}  # type: ignore[attr-defined]
    if robots:
        written["robots_csv"] = write_csv(out / "robots.csv", *_robot_rows(robots))
    return written


def _table1_rows(cases: Mapping) -> tuple[Sequence[str], list]:
    rows = []
    for f, c in cases.items():
        t = c.get("table1_reference")
        if not t:
            continue
        entries = [("grid", 0, t["grid"])]
        entries += [("PA_predicted", i, m) for i, m in enumerate(t["PA_predicted"])]
        entries += [("PA_resimulated", i, m) for i, m in enumerate(t["PA_resimulated"])]
        entries += [("AS", i, m) for i, m in enumerate(t["AS"])]
        entries += [("AS_archive", i, m) for i, m in enumerate(t.get("AS_archive", []))]
        for method, seed, m in entries:
            rows.append([f, method, seed] + [m.get(k) for k in METRIC_COLUMNS])
    return ("friction", "front", "seed") + METRIC_COLUMNS, rows


def _budget_rows(cases: Mapping) -> tuple[Sequence[str], list]:
    rows = []
    for f, c in cases.items():
        b = c.get("budget")
        if not b:
            continue
        curves = {b["metric"]: {m: b.get(m, []) for m in ("grid", "as", "as_archive", "pa")}}
        curves.update(b.get("other_metrics", {}))
        for metric, by_method in curves.items():
            for method in ("grid", "as", "as_archive", "pa"):
                for p in by_method.get(method, []):
                    rows.append([f, METHOD_NAMES[method], metric, p["evaluations"], p["seeds"],
                                 p["median"], p["q25"], p["q75"]])
    return ("friction", "method", "metric", "evaluations", "seeds", "median", "q25",
            "q75"), rows


def _omega_rows(cases: Mapping) -> tuple[Sequence[str], list]:
    rows = []
    for f, c in cases.items():
        for r in (c.get("omega") or {}).get("rows", []):
            w1 = r.get("omega_within_1pct") or [None, None]
            w2 = r.get("omega_within_2pct") or [None, None]
            rows.append([f, r["speed"], r.get("omega_opt"), *w1, *w2, r.get("power_opt"),
                         r.get("alpha_opt_deg"), r.get("beta_opt_deg")])
    return ("friction", "speed_m_s", "omega_opt_rad_s", "omega_1pct_lo", "omega_1pct_hi",
            "omega_2pct_lo", "omega_2pct_hi", "power_opt_W", "alpha_opt_deg",
            "beta_opt_deg"), rows


def _robot_rows(robots: Mapping) -> tuple[Sequence[str], list]:
    rows = []
    for f, by_n in robots.items():
        for r in by_n:
            mid = r["shapes"]["50pct"]
            sl = r["slope"]
            whole = sl["whole"]
            rows.append([f, r["n_links"], r["top_speed"], mid["alpha_deg"], mid["beta_deg"],
                         mid["omega"], whole["value"], *whole["spread"],
                         sl["interior"]["value"], r["all_consistent"]])
    return ("friction", "n_links", "top_speed_m_s", "alpha_at_half_deg", "beta_at_half_deg",
            "omega_at_half_rad_s", "slope_whole", "slope_whole_range_low",
            "slope_whole_range_high", "slope_interior", "consistent_with_report"), rows


# --- report.md ----------------------------------------------------------------------------

def reference_md(cases: Mapping) -> list[str]:
    out = ["## Reference fronts", "",
           "Built from every gait the run simulated, refined by the epsilon-constraint method "
           "(minimise P subject to v_x = v* at target speeds, and maximise v_x) with SLSQP, "
           "pass after pass until a pass moves the front by at most 0.1 % (its power at every "
           "target speed, PCHIP in log v, log P between its points, and its top speed), then "
           "**densified**: targets are added wherever neighbouring optimal points are more "
           "than 1 % apart in speed and at the speed of every gait a dense perturbation check "
           "found below the front, and the check is repeated with a fresh seed until it finds "
           "no gait more than 0.2 % below the front anywhere from 10 % to 99 % of the top "
           "speed. Points above the chord of close neighbours (non-optimal gaits between "
           "optimal ones) are dropped. The model's front starts its densification from the "
           "perfect-tracking front's optimal points re-simulated.", "",
           "| friction | model | points | optimal points | passes | last pass's move | "
           "densifying searches | check rounds | checked gaits | worst below the front | "
           "share > 0.2 % below | optimal at 0.2 % | simulations | top speed (m/s) |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for f, c in cases.items():
        r = c.get("reference")
        if not r:
            continue
        for name in ("model", "kinematic"):
            if name not in r:
                continue
            m = r[name]
            move = m["moves"][-1] if m["moves"] else None
            o = m.get("optimality") or {}
            out.append(f"| {f} | {name} | {m['points']} | {m.get('optimal_points', 'n/a')} | "
                       f"{m['passes']} | {_pct_small(move)} | {m.get('dense_searches', 0)} | "
                       f"{len(m.get('checks', []))} | {o.get('checked', 'n/a')} | "
                       f"{_pc(o.get('worst_excess_pct'))} | "
                       f"{_pct(o.get('share_below_0_2pct'))} | {o.get('passed', 'n/a')} | "
                       f"{m['n_simulated']} | {fmt(m['top_speed'])} |")
    out.append("")
    for f, c in cases.items():
        r = c.get("reference")
        if r and "kinematic_vs_model" in r:
            k = r["kinematic_vs_model"]
            out.append(f"- {f}: the kinematic reference against the model's: median power "
                       f"excess {_pc(k['excess_median_pct'])}, 95th percentile "
                       f"{_pc(k['excess_p95_pct'])}, top speed ratio "
                       f"{fmt(k['top_speed_ratio'], 4)}.")
    out.append("")
    return out


def _pct_small(v: object) -> str:
    return "n/a" if v is None else f"{100 * float(v):.3f} %"


def table1_md(cases: Mapping) -> list[str]:
    out = ["## Table 1 against the reference front", "",
           "Each front of the run against the run model's reference over the window [v_lo, "
           "v_top] (v_lo = 5 % of the reference's top speed). MSE, DI, S are eqs. 27-29 with "
           "the reference as the known front; IGD+ is in units of the reference's range "
           "(0: as good); epsilon is multiplicative (1: as good, below 1: better); HV ratio is "
           "the hypervolume over the reference's; excess is the power over the reference at "
           "the same speed; GD+ is the mean distance of the front's points to the reference, "
           "in the units of IGD+ (0: every point on it). PA is shown as the surrogate "
           "predicts it and re-simulated; AS by its final population and by its archive (every "
           "gait the run simulated).", "",
           "| friction | front | MSE (W) | DI | S | IGD+ | GD+ | epsilon | HV ratio | excess "
           "median | excess p95 | below / above |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for f, c in cases.items():
        t = c.get("table1_reference")
        if not t:
            continue
        rows = [("grid", t["grid"])]
        rows += [(f"PA seed {i} (predicted)", m) for i, m in enumerate(t["PA_predicted"][:1])]
        rows += [(f"PA seed {i} (re-simulated)", m) for i, m in enumerate(t["PA_resimulated"][:1])]
        rows += [(f"AS seed {i} (population)", m) for i, m in enumerate(t["AS"])]
        rows += [(f"AS seed {i} (archive)", m) for i, m in enumerate(t.get("AS_archive", []))]
        for name, m in rows:
            out.append(f"| {f} | {name} | {fmt(m.get('mse'))} | {fmt(m.get('di'))} | "
                       f"{fmt(m.get('s'))} | {fmt(m['igd_plus'], 3)} | "
                       f"{fmt(m.get('gd_plus'), 3)} | {fmt(m['epsilon'])} | "
                       f"{fmt(m['hv_ratio'])} | {_pc(m['excess_median_pct'])} | "
                       f"{_pc(m['excess_p95_pct'])} | {_pct(m['share_below'])} / "
                       f"{_pct(m['share_above'])} |")
    out.append("")
    return out


def study_md(cases: Mapping) -> list[str]:
    out = ["## Parametrization study over seeds, against the reference", "",
           "| friction | cycle | population x generations | MSE to grid median (IQR), W | "
           "IGD+ to reference median (IQR) |", "|---|---|---|---|---|"]
    notes = []
    for f, c in cases.items():
        s = c.get("study_reference")
        if not s:
            continue
        for r in s["cycles"]:
            out.append(f"| {f} | {r['cycle']} | {r['pop_size']} x {r['n_gen']} | "
                       f"{fmt(r['mse_grid_median'], 3)} ({fmt(r['mse_grid_q25'], 3)}-"
                       f"{fmt(r['mse_grid_q75'], 3)}) | {fmt(r['igd_plus_median'], 3)} "
                       f"({fmt(r['igd_plus_q25'], 3)}-{fmt(r['igd_plus_q75'], 3)}) |")
        notes.append(f"{f} ({len(s['seeds'])} seeds): the 5 % rule on the median MSE to the grid "
                     f"stops at {_cycle(s['stop_median_mse_grid'])}, on the median IGD+ at "
                     f"{_cycle(s['stop_median_igd_plus'])}; the median IGD+ first falls inside "
                     f"the last cycle's interquartile range at "
                     f"{_cycle(s['first_cycle_within_final_iqr'])}, "
                     f"so the report's 48 x 80 (cycle 4) is "
                     f"{'supported' if s['report_cycle_supported'] else 'not supported'}.")
    out += [""] + [f"- {n}" for n in notes] + [""]
    return out


def omega_md(cases: Mapping) -> list[str]:
    out = ["## The optimal omega along the front", "",
           "At fixed speeds, the least power over alpha and beta at each fixed omega (kinematic "
           "model, omega in steps of the profile): the optimum and the omega ranges whose "
           "least power is within 1 % and 2 % of it.", "",
           "| friction | speed (m/s) | optimal omega (rad/s) | within 1 % | within 2 % |",
           "|---|---|---|---|---|"]
    for f, c in cases.items():
        for r in (c.get("omega") or {}).get("rows", []):
            if "omega_opt" not in r:
                continue
            w1, w2 = r["omega_within_1pct"], r["omega_within_2pct"]
            out.append(f"| {f} | {fmt(r['speed'], 3)} | {fmt(r['omega_opt'], 3)} | "
                       f"{fmt(w1[0], 3)}-{fmt(w1[1], 3)} | {fmt(w2[0], 3)}-{fmt(w2[1], 3)} |")
    out.append("")
    out += slope_md(cases)
    return out


def _range_text(d: Mapping) -> str:
    return ", ".join(f"{fmt(x['value'], 3)} ({round(100 * x['range'][0])}-"
                     f"{round(100 * x['range'][1])} %)" for x in d.get("by_range", [])
                     if x["value"] is not None)


def slope_md(cases: Mapping) -> list[str]:
    """The reference front's slope by its two definitions, over several speed ranges."""
    models = sorted({c["reference"]["slope"].get("model", "model") for c in cases.values()
                     if c.get("reference")})
    out = ["### The slope d(omega)/d(v_x) of the reference front", "",
           f"On the {', '.join(models)} reference (the one with more optimal points: at fixed "
           "speed the power is flat in omega, so only the searches' optima, not every point "
           "within 0.2 % of the front, locate the optimal omega). "
           "Fitted by least squares with v_x as the abscissa on the front's optimal points: "
           "'whole' takes every one from 5 % of the top speed up, points on omega's bounds "
           "included, as a fit over a whole front (the report's) does; 'interior' leaves out "
           "those on a bound. Each is also fitted over parts of the speed range (in % of the "
           "top speed); 0.85 'fits' a definition when it lies within the spread of those fits. "
           "The points are deterministic optima, so no interval over samples is given; the "
           "local slope along the front is in the figure `slope_local`.", "",
           "| friction | definition | points | slope | over parts of the speed range | spread "
           "| 0.85 fits |", "|---|---|---|---|---|---|---|"]
    for f, c in cases.items():
        r = c.get("reference")
        if not r:
            continue
        sl = r["slope"]
        for name in ("whole", "interior"):
            d = sl[name]
            lo, hi = d.get("spread", [None, None])
            out.append(f"| {f} | {name} | {d.get('n_points')} | {fmt(d['value'], 3)} | "
                       f"{_range_text(d)} | {fmt(lo, 3)}-{fmt(hi, 3)} | "
                       f"{'yes' if d.get('fits_report') else 'no'} |")
    out.append("")
    return out


def robots_md(robots: Mapping) -> list[str]:
    if not robots:
        return []
    out = ["## Which robot did the report simulate?", "",
           "Kinematic reference fronts for n links (the report does not state n). The report: "
           "top speed 7-7.5 m/s, alpha 15-25 deg, beta ~60 deg (sliding) / ~70 deg (rolling), "
           "slope 0.85. Shapes are read at half the top speed.", "",
           "| friction | n | top speed (m/s) | alpha (deg) | beta (deg) | omega (rad/s) | slope, "
           "whole front (spread over speed ranges) | consistent |",
           "|---|---|---|---|---|---|---|---|"]
    matches = {}
    for f, rows in robots.items():
        for r in rows:
            m, s = r["shapes"]["50pct"], r["slope"]["whole"]
            ci = s.get("spread") or [None, None]
            flags = ", ".join(k for k, v in r["consistent"].items() if v) or "none"
            out.append(f"| {f} | {r['n_links']} | {fmt(r['top_speed'], 3)} | "
                       f"{fmt(m['alpha_deg'], 3)} | {fmt(m['beta_deg'], 3)} | "
                       f"{fmt(m['omega'], 3)} | {fmt(s.get('value'), 3)} ({fmt(ci[0], 3)}-"
                       f"{fmt(ci[1], 3)}) | {flags} |")
            if r["all_consistent"]:
                matches.setdefault(f, []).append(r["n_links"])
    out.append("")
    if matches:
        out.append("Consistent with every one of the report's figures: " + "; ".join(
            f"{f}: n = {', '.join(map(str, ns))}" for f, ns in matches.items()) + ".")
    else:
        out.append("No n is consistent with all four of the report's figures at once; the "
                   "'consistent' column names the ones each n matches.")
    out.append("")
    return out


def _cases(summary: Mapping) -> dict:
    return {f: c for f, c in summary["cases"].items() if c.get("reference")}


def headline(summary: Mapping) -> list[str]:
    """The answer to the report's question (empty if the run skipped the reference stages)."""
    from snakemj.output.report_budget import answer_md  # it builds on this module's helpers

    cases = {f: c for f, c in _cases(summary).items() if c.get("budget")}
    return answer_md(cases, summary["config"]["backend"]) if cases else []


def markdown(summary: Mapping) -> list[str]:
    """The other reference sections of report.md (empty if the run skipped the stages)."""
    from snakemj.output.report_budget import budget_md  # it builds on this module's helpers

    cases = _cases(summary)
    if not cases:
        return []
    out = reference_md(cases) + table1_md(cases)
    studied = {f: c for f, c in cases.items() if c.get("budget")}
    if studied:
        out += budget_md(studied) + study_md(studied) + omega_md(studied)
    return out + robots_md(summary.get("robots") or {})
