"""Figures of the Coulomb friction comparison (a run on the ``coulomb`` ground).

* ``coulomb_fronts``: both grounds' reference fronts (log axes) with each ground's optimal
  gaits as they perform on the other;
* ``coulomb_gaits``: the optimal alpha, beta and omega along both fronts, against the speed as a
  fraction of each front's top speed;
* ``coulomb_waste``: the power excess of each ground's optima on the other, against speed.
"""

from __future__ import annotations

from collections.abc import Mapping

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

COULOMB, VISCOUS = "C3", "C0"  # colours of the coulomb ground and the viscous law


def coulomb_fronts(references: Mapping, coulomb: Mapping) -> Figure:
    """P against v on log axes: the Coulomb (run's model) and viscous (perfect tracking) fronts."""
    fig, axes = plt.subplots(1, len(coulomb), figsize=(5.6 * len(coulomb), 4.4), squeeze=False)
    for ax, (f, d) in zip(axes[0], coulomb.items(), strict=True):
        R = references[f].model
        ax.loglog(R.speed, R.power, "-", color=COULOMB, lw=1.4, label="coulomb ground: reference")
        ax.loglog(d.viscous.speed, d.viscous.power, "-", color=VISCOUS, lw=1.4,
                  label="viscous law: reference")
        for (_, P, v), color, label in ((d.viscous_on_coulomb, COULOMB, "viscous optima on the coulomb ground"),
                                        (d.coulomb_on_viscous, VISCOUS, "Coulomb optima on the viscous law")):
            ok = np.isfinite(P) & np.isfinite(v) & (v > 0) & (P > 0)
            ax.loglog(v[ok], P[ok], "o", ms=3.5, mfc="none", color=color, label=label)
        ax.set_title(f"{f}: coulomb ground against the viscous law")
        ax.set_xlabel("forward speed v_x, m/s")
        ax.set_ylabel("mean input power P, W")
        ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def coulomb_gaits(summary_cases: Mapping) -> Figure:
    """Optimal alpha, beta (deg) and omega (rad/s) against v / v_top on both grounds."""
    cases = {f: c["coulomb"] for f, c in summary_cases.items() if c.get("coulomb")}
    fig, grid = plt.subplots(3, len(cases), figsize=(5.0 * len(cases), 7.8), squeeze=False,
                             sharex=True)
    for j, (f, d) in enumerate(cases.items()):
        for i, (key, label) in enumerate((("alpha_deg", "alpha, deg"), ("beta_deg", "beta, deg"),
                                          ("omega", "omega, rad/s"))):
            ax = grid[i, j]
            for ground, color in (("coulomb", COULOMB), ("viscous", VISCOUS)):
                rows = [r for r in d["shapes"][ground] if r[key] is not None]
                ax.plot([r["fraction"] for r in rows], [r[key] for r in rows], "o-", ms=4,
                        color=color, label=f"{ground} ({'ground' if ground == 'coulomb' else 'law'})")
            ax.set_ylabel(label)
            if i == 0:
                ax.set_title(f"{f}: optimal gait along the front")
                ax.legend(fontsize=8)
        grid[-1, j].set_xlabel("speed / the front's top speed")
    fig.tight_layout()
    return fig


def coulomb_waste(summary_cases: Mapping) -> Figure:
    """Power excess (%) of each ground's optima on the other, against the speed reached."""
    cases = {f: c["coulomb"] for f, c in summary_cases.items() if c.get("coulomb")}
    fig, axes = plt.subplots(1, len(cases), figsize=(5.6 * len(cases), 3.8), squeeze=False)
    for ax, (f, d) in zip(axes[0], cases.items(), strict=True):
        for key, color, label in (("viscous_on_coulomb", COULOMB, "viscous optima on the coulomb ground"),
                                  ("coulomb_on_viscous", VISCOUS, "Coulomb optima on the viscous law")):
            rows = d[key]["rows"]
            ax.plot([r["speed"] for r in rows], [r["excess_pct"] for r in rows], "o", ms=4,
                    color=color, label=label)
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xscale("log")
        ax.set_title(f"{f}: power wasted on the other ground")
        ax.set_xlabel("forward speed reached v_x, m/s")
        ax.set_ylabel("power over that ground's optimum, %")
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def all_figures(summary: Mapping, references: Mapping, coulomb: Mapping) -> dict[str, Figure]:
    """Every figure of the Coulomb friction comparison, keyed by file stem."""
    cases = summary["cases"]
    return {"coulomb_fronts": coulomb_fronts(references, coulomb), "coulomb_gaits": coulomb_gaits(cases),
            "coulomb_waste": coulomb_waste(cases)}
