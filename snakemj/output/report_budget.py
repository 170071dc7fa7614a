"""The budget study's sections of report.md: the report's question answered per readout.

* :func:`answer_md`: the simulations NSGA-II needs to match the 9000-gait grid, read by its
  population and by its archive, for every metric, beside the 48-point floor;
* :func:`budget_md`: the error curves at the grids' budgets, the K-point floors, and the
  population sweep (:func:`sweep_md`).
"""

from __future__ import annotations

from collections.abc import Mapping

from snakemj.output.report_reference import METRIC_LABELS, _pc, _pct, fmt


REPORT_BUDGET = 3840  # simulations of the report's NSGA-II run (48 x 80)


def _at(points: list, evaluations: int) -> dict | None:
    near = [p for p in points if p["evaluations"] <= evaluations]
    return near[-1] if near else None


def _need(m: Mapping | None) -> str:
    """Simulations to match the grid, with the bootstrap interval over seeds."""
    if not m:
        return "n/a"
    if m["evaluations"] is None:
        return f"not reached ({_pct(m['reached_share'])} of resamples reach it)"
    lo, hi = m["ci"]
    share = "" if m["reached_share"] >= 0.999 else f", {_pct(m['reached_share'])} reach it"
    return f"{m['evaluations']} ({fmt(lo)}-{'beyond' if hi is None else fmt(hi)}{share})"


def answer_md(cases: Mapping, backend: str) -> list[str]:
    """The answer per case: both readouts of NSGA-II, every metric, and the K-point floors."""
    out = ["## The report's question: is NSGA-II as accurate as the grid with fewer "
           "simulations?", "",
           "NSGA-II can be read two ways. The report reads its **population** (the "
           "non-dominated set of the final population: at most 48 points); a grid is read by "
           "the non-dominated set of **every gait it simulated**, and so is NSGA-II's "
           "**archive** (every gait the run simulated up to that budget). IGD+ and the "
           "hypervolume also reward the number of points, so the best a front of K points on "
           "the reference can read is given beside them; GD+ and the median power excess "
           "measure convergence alone (0 for any points on the reference). Errors are against "
           "the perfect-tracking model's reference front, densified until a dense check "
           "finds no gait below it by more than 0.2 %; 'simulations to match' is the budget "
           "at which NSGA-II's median over seeds first reaches the 9000-gait grid's value, "
           "with a bootstrap 95 % interval over seeds.", ""]
    rows = ["| friction | metric | 9000-gait grid | best of 48 points | NSGA-II population at "
            "3840 | to match: population | NSGA-II archive at 3840 | to match: archive |",
            "|---|---|---|---|---|---|---|---|"]
    verdicts = []
    for f, c in cases.items():
        b = c.get("budget")
        if not b or "match_grid9000" not in b:
            continue
        grid = b.get("grid9000") or {}
        for key, label in METRIC_LABELS.items():
            metric = {"excess_median": "excess_median_pct"}.get(key, key)
            pop = _curve(b, metric, "as")
            arc = _curve(b, metric, "as_archive")
            at_p, at_a = _at(pop, REPORT_BUDGET), _at(arc, REPORT_BUDGET)
            unit = " %" if key == "excess_median" else ""
            rows.append(
                f"| {f} | {label} | {fmt(grid.get(metric), 3)}{unit} | "
                f"{fmt(b['floor'][key].get('48'), 3)}{unit} | "
                f"{fmt(at_p['median'], 3) if at_p else 'n/a'}{unit} | "
                f"{_need(b['match_grid9000']['population'][key])} | "
                f"{fmt(at_a['median'], 3) if at_a else 'n/a'}{unit} | "
                f"{_need(b['match_grid9000']['archive'][key])} |")
        verdicts.append(_verdict(f, b))
    out += rows + [""] + verdicts + [""]
    for f, c in cases.items():
        t = c.get("table1_reference") or {}
        if t:
            e = c["evaluations"]
            pop = ", ".join(fmt(m["igd_plus"], 3) for m in t["AS"])
            arc = ", ".join(fmt(m["igd_plus"], 3) for m in t.get("AS_archive", []))
            out.append(f"- {f}, on the run's model (`{backend}`) against its own reference: "
                       f"the {e['grid']}-gait grid's IGD+ is {fmt(t['grid']['igd_plus'], 3)}; "
                       f"the NSGA-II runs' ({e['AS_per_seed'][0]} simulations each) {pop} "
                       f"read by their population and {arc} by their archive.")
    out.append("")
    return out


def _curve(b: Mapping, metric: str, method: str) -> list:
    if metric == b["metric"]:
        return b.get(method, [])
    return b.get("other_metrics", {}).get(metric, {}).get(method, [])


def _verdict(f: str, b: Mapping) -> str:
    """One sentence per case: what the 3840-simulation claim holds for, per readout."""
    parts = []
    for readout in ("population", "archive"):
        hits = [label for key, label in METRIC_LABELS.items()
                if (m := b["match_grid9000"][readout][key])["evaluations"] is not None
                and m["evaluations"] <= REPORT_BUDGET]
        misses = [label for label in METRIC_LABELS.values() if label not in hits]
        if not hits:
            text = (f"read by its {readout}, NSGA-II matches the 9000-gait grid within 3840 "
                    f"simulations in none of {', '.join(misses)}")
        else:
            text = (f"read by its {readout}, NSGA-II matches the 9000-gait grid within 3840 "
                    f"simulations in {', '.join(hits)}"
                    + (f" but not in {', '.join(misses)}" if misses else ""))
        parts.append(text)
    floor = b["floor"]["igd_plus"].get("48")
    grid = (b.get("grid9000") or {}).get("igd_plus")
    cap = ""
    if floor is not None and grid is not None and floor > grid:
        cap = (f"; 48 points on the reference cannot read an IGD+ below {fmt(floor, 3)}, "
               f"above the grid's {fmt(grid, 3)}, so the population readout cannot match "
               "the grid in IGD+ whatever the search does")
    return f"- **{f}**: " + "; ".join(parts) + cap + "."


def budget_md(cases: Mapping) -> list[str]:
    out = ["## Front error against simulations spent (kinematic model)", "",
           "| friction | simulations | grid IGD+ | NSGA-II population IGD+ median (IQR) | "
           "NSGA-II archive IGD+ median (IQR) | PA IGD+ median |", "|---|---|---|---|---|---|"]
    for f, c in cases.items():
        b = c.get("budget")
        if not b:
            continue
        pa = {p["evaluations"]: p for p in b["pa"]}
        for g in b["grid"]:
            n = g["evaluations"]
            cells = []
            for method in ("as", "as_archive"):
                a = _at(b.get(method, []), n)
                cells.append(f"{fmt(a['median'], 3)} ({fmt(a['q25'], 3)}-{fmt(a['q75'], 3)}) "
                             f"at {a['evaluations']}" if a else "n/a")
            p = pa.get(n)
            out.append(f"| {f} | {n} | {fmt(g['median'], 3)} | {cells[0]} | {cells[1]} | "
                       f"{fmt(p['median'], 3) if p else 'n/a'} |")
    out.append("")
    out.append("NSGA-II (population 48) is read at the last generation within each grid's "
               "budget; its full curves for IGD+, GD+, the median power excess and the HV "
               "ratio, in both readouts, are in `budget.csv` and `summary.json` (see the figure "
               "`budget`). The best a front of K points on the reference can read: " + "; ".join(
                   f"{f} IGD+ {fmt(c['budget']['floor']['igd_plus'].get('48'), 3)} (K = 48), "
                   f"{fmt(c['budget']['floor']['igd_plus'].get('grid'), 3)} (K = "
                   f"{c['budget']['floor_points'].get('grid')}, the grid front's points "
                   "inside the window), "
                   f"HV ratio {fmt(c['budget']['floor']['hv_ratio'].get('48'), 4)} and "
                   f"{fmt(c['budget']['floor']['hv_ratio'].get('grid'), 4)}"
                   for f, c in cases.items() if c.get("budget", {}).get("floor")) + ".")
    out.append("")
    out += sweep_md(cases)
    return out


def sweep_md(cases: Mapping) -> list[str]:
    """NSGA-II at equal budgets with different populations (kinematic model)."""
    rows = []
    for f, c in cases.items():
        for r in (c.get("budget") or {}).get("population_sweep", []):
            p, a = r["population"], r["archive"]
            rows.append(f"| {f} | {r['pop_size']} x {r['n_gen']} | {r['evaluations']} | "
                        f"{r['seeds']} | {fmt(p['igd_plus'], 3)} / {fmt(a['igd_plus'], 3)} | "
                        f"{fmt(p['gd_plus'], 3)} / {fmt(a['gd_plus'], 3)} | "
                        f"{_pc(p['excess_median'])} / {_pc(a['excess_median'])} | "
                        f"{fmt(p['hv_ratio'], 4)} / {fmt(a['hv_ratio'], 4)} |")
    if not rows:
        return []
    return ["## Population against generations at equal budgets (kinematic model)", "",
            "Medians over seeds, read by the final population / by the archive.", "",
            "| friction | population x generations | simulations | seeds | IGD+ | GD+ | "
            "median excess | HV ratio |", "|---|---|---|---|---|---|---|---|", *rows, ""]
