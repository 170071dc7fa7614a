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
METRIC_COLUMNS = ("mse", "di", "s", "igd_plus", "epsilon", "hv_ratio", "excess_median_pct",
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
        for method, seed, m in entries:
            rows.append([f, method, seed] + [m.get(k) for k in METRIC_COLUMNS])
    return ("friction", "front", "seed") + METRIC_COLUMNS, rows


def _budget_rows(cases: Mapping) -> tuple[Sequence[str], list]:
    rows = []
    for f, c in cases.items():
        b = c.get("budget")
        if not b:
            continue
        for method in ("grid", "as", "pa"):
            for p in b[method]:
                rows.append([f, method, p["evaluations"], p["seeds"], p["median"], p["q25"],
                             p["q75"]])
    return ("friction", "method", "evaluations", "seeds", "igd_plus_median", "igd_plus_q25",
            "igd_plus_q75"), rows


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
            rows.append([f, r["n_links"], r["top_speed"], mid["alpha_deg"], mid["beta_deg"],
                         mid["omega"], sl.get("value"), *(sl.get("ci") or [None, None]),
                         r["all_consistent"]])
    return ("friction", "n_links", "top_speed_m_s", "alpha_at_half_deg", "beta_at_half_deg",
            "omega_at_half_rad_s", "slope", "slope_ci_low", "slope_ci_high",
            "consistent_with_report"), rows


# --- report.md ----------------------------------------------------------------------------

def _at(points: list, evaluations: int) -> dict | None:
    near = [p for p in points if p["evaluations"] <= evaluations]
    return near[-1] if near else None


def answer_md(cases: Mapping, backend: str) -> list[str]:
    """The one-sentence answer per case, with its uncertainty."""
    out = ["## The report's question: is NSGA-II as accurate as the grid with fewer "
           "simulations?", ""]
    for f, c in cases.items():
        b = c.get("budget")
        if not b:
            continue
        match = b.get("as_to_match_grid9000")
        grid = b.get("grid9000") or {}
        at = _at(b["as"], 3840)
        seeds = at["seeds"] if at else 0
        if match and match["evaluations"] is not None:
            lo, hi = match["ci"]
            need = (f"NSGA-II (population {b['nsga2']['pop_size']}) needs about "
                    f"{match['evaluations']} simulations (95 % interval over seeds "
                    f"{fmt(lo)}-{'beyond the largest budget' if hi is None else fmt(hi)}) "
                    "to match the front error of the report's 9000-gait grid")
        else:
            need = ("NSGA-II (median over seeds) never reaches the front error of the report's "
                    "9000-gait grid within the budgets run")
        if at and grid.get("igd_plus") is not None:
            enough = at["median"] <= grid["igd_plus"]
            three = (f"at 3840 simulations its median IGD+ is {fmt(at['median'], 3)} "
                     f"(interquartile {fmt(at['q25'], 3)}-{fmt(at['q75'], 3)}, {seeds} seeds) "
                     f"against the grid's {fmt(grid['igd_plus'], 3)}, so 3840 is "
                     f"{'enough' if enough else 'not enough'}")
        else:
            three = "no run reached 3840 simulations"
        out.append(f"- **{f}** (kinematic model, error = IGD+ to its converged reference): "
                   f"{need}; {three}.")
        t = c.get("table1_reference") or {}
        if t:
            e = c["evaluations"]
            as_igd = ", ".join(fmt(m["igd_plus"], 3) for m in t["AS"])
            out.append(f"  On the run's model (`{backend}`), against its own reference: the "
                       f"{e['grid']}-gait grid's IGD+ is {fmt(t['grid']['igd_plus'], 3)}, the "
                       f"NSGA-II runs' ({e['AS_per_seed'][0]} simulations each) {as_igd}.")
    out.append("")
    return out


def reference_md(cases: Mapping) -> list[str]:
    out = ["## Reference fronts", "",
           "Built from every gait the run simulated, then refined by the epsilon-constraint "
           "method (minimise P subject to v_x = v* at evenly spaced target speeds, and maximise "
           "v_x) with SLSQP, pass after pass until a pass moves the front by at most 0.1 %: its "
           "power at every target speed (PCHIP in log v, log P between its points) and its top "
           "speed change by at most 0.1 %. The front keeps the best of every pass; the searches' own "
           "largest change in the last pass (power at a target met on both passes, or top "
           "speed) is given beside it.", "",
           "| friction | model | points | targets met | passes | front's change in the last "
           "pass | searches' change | converged | simulations | top speed (m/s) |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for f, c in cases.items():
        r = c.get("reference")
        if not r:
            continue
        for name in ("model", "kinematic"):
            if name not in r:
                continue
            m = r[name]
            move = m["moves"][-1] if m["moves"] else None
            searches = m["search_moves"][-1] if m.get("search_moves") else None
            out.append(f"| {f} | {name} | {m['points']} | {m['targets_met']} of {m['targets']} "
                       f"| {m['passes']} | {_pct_small(move)} | {_pct_small(searches)} | "
                       f"{m['converged']} | "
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
           "the same speed. PA is shown as the surrogate predicts it and re-simulated.", "",
           "| friction | front | MSE (W) | DI | S | IGD+ | epsilon | HV ratio | excess median "
           "| excess p95 | below / above |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for f, c in cases.items():
        t = c.get("table1_reference")
        if not t:
            continue
        rows = [("grid", t["grid"])]
        rows += [(f"PA seed {i} (predicted)", m) for i, m in enumerate(t["PA_predicted"][:1])]
        rows += [(f"PA seed {i} (re-simulated)", m) for i, m in enumerate(t["PA_resimulated"][:1])]
        rows += [(f"AS seed {i}", m) for i, m in enumerate(t["AS"])]
        for name, m in rows:
            out.append(f"| {f} | {name} | {fmt(m.get('mse'))} | {fmt(m.get('di'))} | "
                       f"{fmt(m.get('s'))} | {fmt(m['igd_plus'], 3)} | {fmt(m['epsilon'])} | "
                       f"{fmt(m['hv_ratio'])} | {_pc(m['excess_median_pct'])} | "
                       f"{_pc(m['excess_p95_pct'])} | {_pct(m['share_below'])} / "
                       f"{_pct(m['share_above'])} |")
    out.append("")
    return out


def budget_md(cases: Mapping) -> list[str]:
    out = ["## Front error against simulations spent (kinematic model)", "",
           "| friction | simulations | grid IGD+ | NSGA-II IGD+ median (IQR) | PA IGD+ median |",
           "|---|---|---|---|---|"]
    for f, c in cases.items():
        b = c.get("budget")
        if not b:
            continue
        pa = {p["evaluations"]: p for p in b["pa"]}
        for g in b["grid"]:
            n = g["evaluations"]
            a = _at(b["as"], n)
            a_txt = (f"{fmt(a['median'], 3)} ({fmt(a['q25'], 3)}-{fmt(a['q75'], 3)}) at {a['evaluations']}"
                     if a else "n/a")
            p = pa.get(n)
            out.append(f"| {f} | {n} | {fmt(g['median'], 3)} | {a_txt} | "
                       f"{fmt(p['median'], 3) if p else 'n/a'} |")
    out.append("")
    out.append("NSGA-II is read at the last generation within each grid's budget; its full "
               "curve, and HV ratio, power excess and epsilon for every method, are in "
               "`budget.csv` and `summary.json` (see the figure `budget`).")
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
    for f, c in cases.items():
        r = c.get("reference")
        if not r:
            continue
        s = r["slope"]
        if s["value"] is None:
            out.append(f"- {f}: too few interior points for a slope ({s['n_points']}).")
            continue
        out.append(f"- {f}: slope d(omega)/d(v_x) on the reference ({s['interior']}, "
                   f"{s['n_points']} points, v_x {fmt(s['speed_range'][0], 3)}-"
                   f"{fmt(s['speed_range'][1], 3)} m/s; {s['n_on_bounds']} targets on a bound) "
                   f"= {fmt(s['value'], 3)}, 95 % bootstrap interval {fmt(s['ci'][0], 3)}-"
                   f"{fmt(s['ci'][1], 3)}: 0.85 is "
                   f"{'inside' if s.get('contains_report') else 'outside'} it.")
    out.append("")
    return out


def robots_md(robots: Mapping) -> list[str]:
    if not robots:
        return []
    out = ["## Which robot did the report simulate?", "",
           "Kinematic reference fronts for n links (the report does not state n). The report: "
           "top speed 7-7.5 m/s, alpha 15-25 deg, beta ~60 deg (sliding) / ~70 deg (rolling), "
           "slope 0.85. Shapes are read at half the top speed.", "",
           "| friction | n | top speed (m/s) | alpha (deg) | beta (deg) | omega (rad/s) | slope "
           "(95 % CI) | consistent |", "|---|---|---|---|---|---|---|---|"]
    matches = {}
    for f, rows in robots.items():
        for r in rows:
            m, s = r["shapes"]["50pct"], r["slope"]
            ci = s.get("ci") or [None, None]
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
    cases = {f: c for f, c in _cases(summary).items() if c.get("budget")}
    return answer_md(cases, summary["config"]["backend"]) if cases else []


def markdown(summary: Mapping) -> list[str]:
    """The other reference sections of report.md (empty if the run skipped the stages)."""
    cases = _cases(summary)
    if not cases:
        return []
    out = reference_md(cases) + table1_md(cases)
    studied = {f: c for f, c in cases.items() if c.get("budget")}
    if studied:
        out += budget_md(studied) + study_md(studied) + omega_md(studied)
    return out + robots_md(summary.get("robots") or {})
