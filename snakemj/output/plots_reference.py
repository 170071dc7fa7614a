"""Figures of the reference-front analysis (drawn from the summary and the reference data).

* ``reference_fronts``: each case's reference front with the grid, PA and AS fronts, and
  their power excess over it at matched speed;
* ``budget``: IGD+, GD+, the median power excess and the hypervolume ratio against
  simulations spent, for grids, NSGA-II (population and archive readouts) and PA;
* ``slope_local``: the local slope d(omega)/d(v_x) along each reference front;
* ``omega_profile``: the least power at fixed speed and fixed omega, relative to the optimum;
* ``study_seeds``: the parametrization study over seeds, against the grid and the reference;
* ``robots``: top speed and optimal shape against the number of links.
"""

from __future__ import annotations

from collections.abc import Mapping

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from snakemj.study.metrics import interpolate_known  # noqa: E402


def _axes(n: int, *, height: float = 3.6, width: float = 5.2):
    fig, axes = plt.subplots(1, n, figsize=(width * n, height), squeeze=False)
    return fig, axes[0]


def _excess(front: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    front = front[np.isfinite(front).all(axis=1)]
    lo, hi = reference[:, 1].min(), reference[:, 1].max()
    inside = front[(front[:, 1] >= lo) & (front[:, 1] <= hi)]
    return inside[:, 1], 100 * (inside[:, 0] / interpolate_known(reference, inside[:, 1]) - 1)


def reference_fronts(cases: Mapping, references: Mapping) -> Figure:
    """Reference front and the run's fronts (top), their power excess over it (bottom)."""
    fig, grid = plt.subplots(2, len(references), figsize=(5.6 * len(references), 7.2),
                             squeeze=False, sharex="col")
    for j, (f, ref) in enumerate(references.items()):
        case = cases[f]
        R = ref.model.front
        top, bottom = grid[0, j], grid[1, j]
        top.plot(R[:, 1], R[:, 0], "k-", lw=1.2, label="reference")
        series = [("grid", case.known.front, "o", "C0")]
        series += [("PA (re-simulated)" if i == 0 else None,
                    np.column_stack([P, v]), "s", "C1")
                   for i, (_, P, v) in enumerate(ref.pa_resimulated)]
        series += [("AS" if i == 0 else None, r.front, "^", "C2")
                   for i, r in enumerate(case.as_runs)]
        for label, F, marker, color in series:
            top.plot(F[:, 1], F[:, 0], marker, ms=3, color=color, alpha=0.6, ls="none",
                     label=label)
            v, e = _excess(F, R)
            bottom.plot(v, e, marker, ms=3, color=color, alpha=0.6, ls="none")
        bottom.axhline(0.0, color="k", lw=0.8)
        top.set_title(f"{f}: fronts against the reference ({case.grid.metadata['settings']['backend']})")
        top.set_ylabel("mean input power P, W")
        bottom.set_ylabel("power excess over the reference, %")
        bottom.set_xlabel("forward speed v_x, m/s")
        bottom.set_ylim(-5, max(20.0, min(100.0, bottom.get_ylim()[1])))
        top.legend(fontsize=8)
    fig.tight_layout()
    return fig


BUDGET_PANELS = (("igd_plus", "igd_plus", "IGD+ (fraction of the reference's range)", True),
                 ("gd_plus", "gd_plus", "GD+ (same units)", True),
                 ("excess_median_pct", "excess_median", "median power excess, %", False),
                 ("hv_ratio", "hv_ratio", "hypervolume ratio", False))


def _budget_curve(b: Mapping, metric: str, method: str) -> list:
    if metric == b["metric"]:
        return b.get(method, [])
    return b.get("other_metrics", {}).get(metric, {}).get(method, [])


def budget(summary_cases: Mapping) -> Figure:
    """Each metric against simulations (log axis), one row per case: grids, NSGA-II read by
    its population and by its archive (median, IQR over seeds), PA, and the best a front of
    48 points on the reference can read."""
    fig, grid = plt.subplots(len(summary_cases), len(BUDGET_PANELS),
                             figsize=(4.6 * len(BUDGET_PANELS), 3.8 * len(summary_cases)),
                             squeeze=False)
    for row, (f, c) in zip(grid, summary_cases.items()):
        b = c["budget"]
        for ax, (metric, key, label, log_y) in zip(row, BUDGET_PANELS):
            g = _budget_curve(b, metric, "grid")
            ax.plot([p["evaluations"] for p in g], [p["median"] for p in g], "o-", color="C0",
                    ms=4, label="grid (every gait)")
            for method, color, name in (("as", "C2", "NSGA-II population"),
                                        ("as_archive", "C3", "NSGA-II archive")):
                a = _budget_curve(b, metric, method)
                n = [p["evaluations"] for p in a]
                ax.plot(n, [p["median"] for p in a], "-", color=color, label=name)
                ax.fill_between(n, [p["q25"] for p in a], [p["q75"] for p in a], color=color,
                                alpha=0.2, lw=0)
            pa = _budget_curve(b, metric, "pa")
            ax.plot([p["evaluations"] for p in pa], [p["median"] for p in pa], "s", color="C1",
                    ms=4, label="PA (surrogate of each grid)")
            floor = (b.get("floor") or {}).get(key, {}).get("48")
            if floor is not None and floor > 0:
                ax.axhline(floor, color="C2", lw=0.9, ls=":", label="best of 48 points")
            for x in (3840, 9000):
                ax.axvline(x, color="0.6", lw=0.8, ls="--")
            ax.set_xscale("log")
            shown = [p["median"] for m in ("grid", "as", "as_archive", "pa")
                     for p in _budget_curve(b, metric, m)]
            if log_y or (metric == "excess_median_pct" and min(shown, default=1.0) > 0):
                ax.set_yscale("log")
            elif metric == "excess_median_pct":
                ax.set_yscale("symlog", linthresh=0.1)
            ax.set_xlabel("simulations spent")
            ax.set_ylabel(label)
            ax.set_title(f"{f} ({b['model']} model)", fontsize=9)
        row[0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def slope_local(summary_cases: Mapping) -> Figure:
    """The local slope d(omega)/d(v_x) along each reference front, and the optimal omega."""
    fig, axes = _axes(2, height=3.6, width=5.4)
    for f, c in summary_cases.items():
        sl = c["reference"]["slope"]
        local = sl.get("local") or {}
        if not local:
            continue
        v = np.array(local["speed"], dtype=float)
        k = np.array([np.nan if x is None else x for x in local["slope"]], dtype=float)
        axes[0].plot(v, k, "-o", ms=3, label=f)
    axes[0].axhline(0.85, color="0.5", ls="--", lw=0.8, label="report: 0.85")
    axes[0].set_xlabel("forward speed v_x, m/s")
    axes[0].set_ylabel("local d(omega)/d(v_x), (rad/s)/(m/s)")
    axes[0].set_title("local slope (least squares over +-10 % of the top speed)", fontsize=9)
    axes[0].legend(fontsize=8)
    for f, c in summary_cases.items():
        pts = c["reference"]["model"].get("optimal_omega") or {}
        if pts:
            axes[1].plot(pts["speed"], pts["omega"], ".", ms=3, label=f)
    axes[1].set_xlabel("forward speed v_x, m/s")
    axes[1].set_ylabel("optimal omega, rad/s")
    axes[1].set_title("the reference front's optimal points", fontsize=9)
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    return fig


def omega_profile(summary_cases: Mapping) -> Figure:
    """Least power at fixed speed and omega over the optimum's, per speed (kinematic model)."""
    fig, axes = _axes(len(summary_cases), height=4.0, width=5.6)
    for ax, (f, c) in zip(axes, summary_cases.items()):
        o = c["omega"]
        omegas = np.asarray(o["omegas"])
        cmap = plt.get_cmap("viridis")
        rows = o["rows"]
        for i, row in enumerate(rows):
            if "power_opt" not in row:
                continue
            P = np.asarray(o["power"][i], dtype=float)
            v = np.asarray(o["speed"][i], dtype=float)
            ok = np.isfinite(P) & (np.abs(v / row["speed"] - 1) <= 1e-3)
            ax.plot(omegas[ok], 100 * (P[ok] / row["power_opt"] - 1), "-o", ms=2.5,
                    color=cmap(i / max(len(rows) - 1, 1)), label=f"{row['speed']:.2f} m/s")
        for level in (1, 2):
            ax.axhline(level, color="0.5", lw=0.8, ls="--")
        ax.set_ylim(-0.2, 10)
        ax.set_xlabel("omega, rad/s (fixed)")
        ax.set_ylabel("least power over the optimum at that speed, %")
        ax.set_title(f"{f}: how flat the front is in omega")
        ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    return fig


def study_seeds(summary_cases: Mapping) -> Figure:
    """IGD+ to the reference and MSE to the grid per cycle: median and IQR over seeds."""
    fig, axes = _axes(2, height=3.6, width=5.4)
    for f, c in summary_cases.items():
        rows = c["study_reference"]["cycles"]
        k = [r["cycle"] for r in rows]
        for ax, name in zip(axes, ("igd_plus", "mse_grid")):
            line, = ax.plot(k, [r[f"{name}_median"] for r in rows], "o-", label=f)
            ax.fill_between(k, [r[f"{name}_q25"] for r in rows], [r[f"{name}_q75"] for r in rows],
                            color=line.get_color(), alpha=0.2, lw=0)
    axes[0].set_ylabel("IGD+ to the reference")
    axes[1].set_ylabel("MSE to the grid front, W (eq. 27)")
    for ax in axes:
        ax.axvline(4, color="0.5", lw=0.8, ls="--")
        ax.set_xlabel("cycle k (population 12 k, 20 k generations)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def robots(robot_rows: Mapping) -> Figure:
    """Top speed and the optimal alpha and beta at half the top speed, against n."""
    fig, axes = _axes(3, height=3.4, width=4.4)
    for f, rows in robot_rows.items():
        n = [r["n_links"] for r in rows]
        axes[0].plot(n, [r["top_speed"] for r in rows], "o-", label=f)
        axes[1].plot(n, [r["shapes"]["50pct"]["alpha_deg"] for r in rows], "o-", label=f)
        axes[2].plot(n, [r["shapes"]["50pct"]["beta_deg"] for r in rows], "o-", label=f)
    axes[0].axhspan(7.0, 7.5, color="0.85", label="report")
    axes[1].axhspan(15.0, 25.0, color="0.85")
    axes[2].axhline(60.0, color="0.6", ls="--")
    axes[2].axhline(70.0, color="0.6", ls=":")
    for ax, label in zip(axes, ("top speed, m/s", "optimal alpha at v_top / 2, deg",
                                "optimal beta at v_top / 2, deg")):
        ax.set_xlabel("links n")
        ax.set_ylabel(label)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def all_figures(summary: Mapping, cases: Mapping, references: Mapping) -> dict[str, Figure]:
    """Every figure of the reference analysis, keyed by file stem."""
    sc = {f: summary["cases"][f] for f in references}
    figs = {"reference_fronts": reference_fronts(cases, references)}
    studied = {f: c for f, c in sc.items() if c.get("budget")}
    if studied:
        figs.update(budget=budget(studied), omega_profile=omega_profile(studied),
                    study_seeds=study_seeds(studied))
    figs["slope_local"] = slope_local(sc)
    if summary.get("robots"):
        figs["robots"] = robots(summary["robots"])
    return figs
