"""The Coulomb friction section of ``report.md`` and its CSV file (a run on the ``coulomb`` ground).

The numbers come from the summary's per-case ``coulomb`` entry
(:func:`snakemj.pipeline.coulomb.summarise_coulomb`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path

from snakemj.output.report_reference import fmt

WASTE_HEADER = ("case", "direction", "alpha_deg", "beta_deg", "omega_rad_s", "power_W",
                "speed_m_s", "excess_pct")
DIRECTIONS = {"viscous_on_coulomb": "viscous-optimal gaits on the coulomb ground",
              "coulomb_on_viscous": "Coulomb-optimal gaits on the viscous law"}


def _dry_cases(summary: Mapping) -> dict:
    return {f: c["coulomb"] for f, c in summary["cases"].items() if c.get("coulomb")}


def write_tables(summary: Mapping, out: Path, write_csv: Callable) -> dict[str, Path]:
    """``coulomb.csv``: every cross-evaluated gait with its power excess (empty if no Coulomb run)."""
    cases = _dry_cases(summary)
    if not cases:
        return {}
    rows = [[f, direction, r["alpha_deg"], r["beta_deg"], r["omega"], r["power"], r["speed"],
             r["excess_pct"]]
            for f, d in cases.items() for direction in DIRECTIONS for r in d[direction]["rows"]]
    return {"coulomb_csv": write_csv(out / "coulomb.csv", WASTE_HEADER, rows)}


def _shape_rows(d: Mapping) -> list[str]:
    out = ["| v / v_top | Coulomb: v m/s | alpha deg | beta deg | omega rad/s | viscous: v m/s "
           "| alpha deg | beta deg | omega rad/s |", "|" + "---|" * 9]
    for coulomb, visc in zip(d["shapes"]["coulomb"], d["shapes"]["viscous"], strict=True):
        cells = [fmt(coulomb["fraction"], 2)]
        for s in (coulomb, visc):
            cells += [fmt(s["speed"], 3), fmt(s["alpha_deg"], 3), fmt(s["beta_deg"], 3),
                      fmt(s["omega"], 3)]
        out.append("| " + " | ".join(cells) + " |")
    return out


def _waste_sentence(label: str, w: Mapping) -> str:
    if w.get("median_pct") is None:
        return f"{label}: no gait reached the other front's speed window."
    return (f"{label}: {w['n_inside']} of {w['n_gaits']} gaits inside the other front's window "
            f"({fmt(w['window'][0], 3)}-{fmt(w['window'][1], 3)} m/s) need a median "
            f"{fmt(w['median_pct'], 3)} % more power than that ground's optimum at the same "
            f"speed (95th percentile {fmt(w['p95_pct'], 3)} %, at most {fmt(w['max_pct'], 3)} %; "
            f"{fmt(100 * w['share_above'], 3)} % of them waste more than 1 %).")


def markdown(summary: Mapping) -> list[str]:
    """The section "Coulomb friction (beyond the report)" (empty if the run is not on the coulomb ground)."""
    cases = _dry_cases(summary)
    if not cases:
        return []
    robot = summary["config"]["robot"]
    out = ["## Coulomb friction (beyond the report)", "",
           f"The run's ground is anisotropic Coulomb friction (mu_t = {robot.get('mu_t')}, "
           f"mu_n = {robot.get('mu_n')}, normal force m g per link); the viscous law of the "
           f"report (c_t = {robot['c_t']}, c_n = {robot['c_n']} N s/m) gives the same robot's "
           "viscous front, on the perfect-tracking model. Each ground's optimal gaits are then "
           "run on the other ground and their power is compared with that ground's own optimum "
           "at the speed they reach (power excess at matched speed).", ""]
    for f, d in cases.items():
        top = d["top_speed"]
        v = d["viscous_reference"]
        out += [f"### {f}", "",
                f"Top speed: {fmt(top['coulomb'], 4)} m/s on the coulomb ground, {fmt(top['viscous'], 4)} "
                f"m/s with the viscous law. Viscous reference: {v['points']} points, "
                f"{'converged' if v['converged'] else 'not converged'} "
                f"(last pass moved the front by at most "
                f"{fmt(100 * v['moves'][-1], 2) if v['moves'] else '-'} %).", "",
                "Optimal gaits along both fronts, at the same fractions of each front's top "
                "speed:", ""]
        out += _shape_rows(d) + [""]
        out += [f"- {_waste_sentence(DIRECTIONS[k].capitalize(), d[k])}" for k in DIRECTIONS]
        out.append("")
    out += ["Figures: `coulomb_fronts` (both grounds' fronts and the cross-evaluated gaits), "
            "`coulomb_gaits` (the optimal alpha, beta, omega along them), `coulomb_waste` (the power "
            "excess against speed); every cross-evaluated gait is in `coulomb.csv`.", ""]
    return out

