"""The families study's outputs: fronts figure, savings figure, tables, summary and a video.

:func:`write_families` writes into the output folder ``fronts.png`` (each family's reference
front beside the serpenoid's, per ground and friction case), ``savings.png`` (the power
saved at matched speed across the speed range), ``report.md`` (the tables), ``summary.json``
(every figure of the tables), ``fronts/<ground>_<friction>_<family>.csv`` and, unless told
not to, ``best_vs_serpenoid.gif``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from snakemj.files import atomic_write_text, jsonable
from snakemj.physics.families import family
from snakemj.pipeline.families import FamiliesResult
from snakemj.pipeline.families_validate import MUJOCO_GROUND
from snakemj.study.families import cmaes_passed
from snakemj.study.indicators import reference_power

_STYLE = {"serpenoid": ("k", "-"), "taper": ("tab:green", "--"), "harmonic": ("tab:blue", "-"),
          "harmonic2": ("tab:cyan", ":"), "fourier1": ("tab:orange", "-"),
          "fourier2": ("tab:red", "--"), "fourier3": ("tab:purple", ":")}


def _panels(result: FamiliesResult) -> list[tuple[str, str]]:
    c = result.config
    return [(g, f) for g in c.grounds for f in c.frictions]


def fronts_figure(result: FamiliesResult) -> Figure:
    """P_in (W) against v_x (m/s), log-log, one panel per ground and friction case."""
    panels = _panels(result)
    fig = Figure(figsize=(5.2 * len(result.config.frictions), 4.0 * len(result.config.grounds)),
                 layout="constrained")
    axes = fig.subplots(len(result.config.grounds), len(result.config.frictions),
                        squeeze=False).ravel()
    for ax, (ground, friction) in zip(axes, panels):
        for name in result.config.families_on(ground):
            f = result.fronts[ground, friction, name]
            color, ls = _STYLE.get(name, ("0.5", "-"))
            ax.plot(f.speed, f.power, color=color, ls=ls, lw=1.2, label=name)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("forward speed v_x (m/s)")
        ax.set_ylabel("mean input power P_in (W)")
        ax.set_title(f"{friction}, {ground} law (perfect tracking)")
        ax.legend(fontsize=8)
    return fig


def savings_figure(result: FamiliesResult) -> Figure:
    """Power saved over the serpenoid, % of its power, against v / (serpenoid's top speed)."""
    panels = _panels(result)
    fig = Figure(figsize=(5.2 * len(result.config.frictions), 3.6 * len(result.config.grounds)),
                 layout="constrained")
    axes = fig.subplots(len(result.config.grounds), len(result.config.frictions),
                        squeeze=False).ravel()
    for ax, (ground, friction) in zip(axes, panels):
        serp = result.fronts[ground, friction, "serpenoid"]
        top = float(serp.speed.max())
        v = np.geomspace(0.1 * top, 0.99 * top, 200)
        base = reference_power(serp.front, v)
        for name in result.config.families_on(ground)[1:]:
            f = result.fronts[ground, friction, name]
            color, ls = _STYLE.get(name, ("0.5", "-"))
            ax.plot(v / top, 100 * (1 - reference_power(f.front, v) / base), color=color,
                    ls=ls, lw=1.2, label=name)
        ax.axhline(0.0, color="k", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel("v_x / serpenoid's top speed")
        ax.set_ylabel("power saved at matched speed (%)")
        ax.set_title(f"{friction}, {ground} law")
        ax.legend(fontsize=8)
    return fig


def _pct(x: float) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.2f}"


def _worst(rows: list[dict]) -> str:
    """The lowest excess of a CMA-ES round, % vs the front, and the fraction it was at."""
    finite = [r for r in rows if r["excess_pct"] is not None and math.isfinite(r["excess_pct"])]
    if not finite:
        return "n/a"
    r = min(finite, key=lambda r: r["excess_pct"])
    return f"{r['excess_pct']:.2f} at {r['fraction']:g}"


def fronts_table(result: FamiliesResult) -> str:
    """One row per ground, case and family: its front, checks and savings."""
    lines = ["| ground | case | family | parameters | points | gaits simulated | dense check: "
             "worst % below | CMA-ES rounds | first CMA-ES: lowest % vs front (at fraction "
             "of the family's top speed) | last CMA-ES, on the front reported | saved "
             "median % | saved at 25/50/75 % of the serpenoid's top speed | "
             "top speed gain % |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    n = result.config.robot.n_links
    for ground, friction in _panels(result):
        for name in result.config.families_on(ground):
            f = result.fronts[ground, friction, name]
            check = f.optimality
            worst = -check.get("worst_excess_pct", math.nan) if check else math.nan
            passed = "" if check.get("passed") else " (failed)"
            rounds = result.rounds[ground, friction, name]
            cma, again = _worst(rounds[0]), _worst(rounds[-1])
            if not cmaes_passed(rounds[-1]):
                again += " (beaten)"
            s = result.savings.get((ground, friction, name))
            saved = ("—", "—", "—") if s is None else (
                _pct(s["saved_median_pct"]), "/".join(_pct(v) for v in s["saved_at"].values()),
                _pct(s["top_speed_gain_pct"]))
            lines.append(f"| {ground} | {friction} | {name} | {family(name, n_links=n).n_var} | "
                         f"{len(f.speed)} | {f.n_simulated} | {_pct(max(worst, 0.0))}{passed} | "
                         f"{len(rounds)} | {cma} | {again} | {saved[0]} | {saved[1]} | "
                         f"{saved[2]} |")
    return "\n".join(lines)


def mujoco_saved(result: FamiliesResult, ground: str, friction: str, row: dict,
                 serpenoid: dict) -> float:
    """%, the power a family's gait saves on MuJoCo over the serpenoid's, at matched speed.

    The two gaits' MuJoCo speeds differ a little; the serpenoid's MuJoCo power is carried
    to the family gait's speed along the serpenoid's perfect-tracking front,
    P_s(v_f) = P_s^MuJoCo P_front(v_f) / P_front(v_s).
    """
    front = result.fronts[ground, friction, "serpenoid"].front
    carried = serpenoid["mujoco_power"] * (
        reference_power(front, np.array([row["mujoco_speed"]]))[0]
        / reference_power(front, np.array([serpenoid["mujoco_speed"]]))[0])
    return 100.0 * (1.0 - row["mujoco_power"] / carried)


def validation_table(result: FamiliesResult) -> str:
    """The MuJoCo re-simulation of each family's optima at 25/50/75 % of the top speed."""
    lines = ["| ground (MuJoCo) | case | family | fraction | perfect tracking P (W) / v (m/s) | "
             "MuJoCo P (W) / v (m/s) | MuJoCo saved % at matched speed | status |",
             "|---|---|---|---|---|---|---|---|"]
    for (ground, friction), rows in result.validation.items():
        serp = {r["fraction"]: r for r in rows if r["family"] == "serpenoid"}
        for r in rows:
            saved = (math.nan if r["family"] == "serpenoid"
                     else mujoco_saved(result, ground, friction, r, serp[r["fraction"]]))
            lines.append(
                f"| {MUJOCO_GROUND[ground]} | {friction} | {r['family']} | {r['fraction']:g} | "
                f"{r['kinematic_power']:.4g} / {r['kinematic_speed']:.4g} | "
                f"{r['mujoco_power']:.4g} / {r['mujoco_speed']:.4g} | "
                f"{'—' if r['family'] == 'serpenoid' else _pct(saved)} | {r['status']} |")
    return "\n".join(lines)


def summary(result: FamiliesResult) -> dict:
    """Every figure of the tables, JSON-ready."""
    return jsonable({
        "robot": dataclasses.asdict(result.config.robot),
        "families": list(result.config.families),
        "limits": dataclasses.asdict(result.config.limits),
        "fronts": {"/".join(k): {"points": len(f.speed), "n_simulated": f.n_simulated,
                                 "nsga2_simulated": f.nsga2_simulated,
                                 "optimality": f.optimality,
                                 "top_speed": float(f.speed.max())}
                   for k, f in result.fronts.items()},
        "cmaes_rounds": {"/".join(k): [[{key: r[key] for key in ("fraction", "target",
                                                                "excess_pct")} for r in rows]
                                       for rows in v] for k, v in result.rounds.items()},
        "savings": {"/".join(k): v for k, v in result.savings.items()},
        "validation": {"/".join(k): v for k, v in result.validation.items()},
        "timings": {k: {"seconds": t.seconds, "computed_seconds": t.computed_seconds,
                        "cached": t.cached} for k, t in result.timings.items()},
    })


def markdown(result: FamiliesResult) -> str:
    """report.md: what was compared, and the two tables."""
    c = result.config
    limits = c.limits
    total = result.timings["total"]
    return "\n".join([
        "# Gait families against the serpenoid",
        "",
        f"Robot: n = {c.robot.n_links}, m = {c.robot.mass:g} kg, l = {c.robot.half_length:g} m, "
        f"c_t = {c.robot.c_t:g}, c_n = {c.robot.c_n:g} N s/m; Coulomb mu_t = {c.robot.mu_t:g}, "
        f"mu_n = {c.robot.mu_n:g}. Fronts of the perfect-tracking model. Every gait keeps "
        f"its joints within |phi| <= {math.degrees(limits.angle):g} deg and |phi'| <= "
        f"{limits.rate:.4g} rad/s, the serpenoid's bounds' largest angle and rate.",
        "",
        "Each front: NSGA-II read by its archive (seeded with the fronts of the families it "
        "contains), refined at target speeds, densified until a dense perturbation check "
        "finds no gait more than 0.2 % below it ('worst % below' is that check's own). "
        f"CMA-ES at {len(c.cmaes.fractions)} speeds "
        f"({100 * min(c.cmaes.fractions):g}-{100 * max(c.cmaes.fractions):g} % of the "
        "family's own top speed) is an independent check: a negative figure is a gait it "
        "found below the front (the lowest of its speeds is shown). While a round finds a gait "
        "more than 0.2 % below, or the front fails its own dense check, the round's gaits "
        "are folded into the front, which is densified "
        "again from them (its dense check then the last, with new seeds), and CMA-ES runs "
        f"again with new seeds on the folded front, at most {c.cmaes_rounds} rounds. The "
        "front reported (its points, savings and MuJoCo rows) is the envelope of the last "
        "front, the last round's gaits below it and the fronts of the families it "
        "contains: it lies at or below the best gait any search found at each speed. "
        "'(beaten)' marks a front whose last round still found a gait more than 0.2 % "
        "below: there the front is not shown optimal, and its saving is a lower bound.",
        "",
        "Saved: 100 (1 - P_family(v) / P_serpenoid(v)) at matched speed v, median over "
        "10-99 % of the serpenoid's top speed.",
        "",
        fronts_table(result),
        "",
        "## On MuJoCo",
        "",
        "Each family's optimal gaits at 25/50/75 % of the serpenoid's top speed, simulated "
        "on MuJoCo (the contact ground for the viscous law). The saving is at matched "
        "speed: the serpenoid's MuJoCo power carried to the family gait's MuJoCo speed "
        "along the serpenoid's perfect-tracking front.",
        "",
        validation_table(result) if result.validation else "(not run)",
        "",
        f"Computed in {total.computed_seconds:.0f} s of stage time; this run took "
        f"{total.seconds:.0f} s.",
        "",
    ])


def write_families(result: FamiliesResult, out: Path | str, *, dpi: int = 110) -> dict:
    """Write the figures, tables, summary and fronts into ``out``; return the paths.

    Raises:
        OSError: if the folder cannot be written.
    """
    out = Path(out)
    (out / "fronts").mkdir(parents=True, exist_ok=True)
    written = {}
    for stem, fig in (("fronts", fronts_figure(result)), ("savings", savings_figure(result))):
        path = out / f"{stem}.png"
        fig.savefig(path, dpi=dpi)
        written[stem] = path
    n = result.config.robot.n_links
    for (ground, friction, name), f in result.fronts.items():
        fam = family(name, n_links=n)
        header = ",".join(fam.columns + ("power_W", "speed_m_s"))
        rows = np.column_stack([fam.to_degrees(f.X), f.power, f.speed])
        text = header + "\n" + "\n".join(",".join(repr(float(x)) for x in row) for row in rows)
        atomic_write_text(out / "fronts" / f"{ground}_{friction}_{name}.csv", text + "\n")
    atomic_write_text(out / "report.md", markdown(result))
    atomic_write_text(out / "summary.json", json.dumps(summary(result), indent=1))
    written.update(report=out / "report.md", summary=out / "summary.json")
    return written


def best_vs_serpenoid(result: FamiliesResult, out: Path, *, fraction: float = 0.5,
                      seconds: float = 4.0, fps: float = 12.0,
                      size: tuple[int, int] = (320, 200)) -> Path:
    """A GIF of the family that saves most at ``fraction`` of the top speed, beside the serpenoid.

    On the first ground and friction case of the study, each front's gait nearest to that
    speed is simulated on MuJoCo (the viscous law's contact ground, or the coulomb ground) from
    the start :func:`~snakemj.engine.evaluate.evaluate` gives it, and drawn off-screen.

    Raises:
        RenderBackendError: if no OpenGL back-end works.
        ParameterError: if the study holds no family besides the serpenoid.
    """
    from snakemj.engine.setup import Setup
    from snakemj.output.media import annotate, write_gif
    from snakemj.output.render import FrameRenderer, travel_heading
    from snakemj.params import ParameterError

    c = result.config
    ground, friction = c.grounds[0], c.frictions[0]
    others = [f for f in c.families_on(ground) if f != "serpenoid"]
    if not others:
        raise ParameterError("the study holds no family besides the serpenoid")
    key = f"{fraction:g}"
    best = max(others, key=lambda f: result.savings[ground, friction, f]["saved_at"][key])
    serp = result.fronts[ground, friction, "serpenoid"]
    target = fraction * float(serp.speed.max())
    robot = dataclasses.replace(c.robot, friction=friction)
    setup = Setup(robot=robot, backend="mujoco", ground=MUJOCO_GROUND[ground])
    model = setup.make_backend()
    frames = max(1, round(seconds * fps))
    columns = []
    for name in ("serpenoid", best):
        front = result.fronts[ground, friction, name]
        i = int(np.argmin(np.abs(front.speed - target)))
        fam = family(name, n_links=robot.n_links)
        wave = front.X[i:i + 1] if name == "serpenoid" else fam.waveforms(front.X[i:i + 1],
                                                                          robot.n_links)
        traj = model.trajectory(wave[0], interval=1.0 / fps, count=frames, max_dt=2e-3)
        label = [name, f"optimum {front.power[i]:.4g} W at {front.speed[i]:.3g} m/s "
                       "(perfect tracking)"]
        with FrameRenderer(setup=setup, size=size, heading=travel_heading(traj)) as fr:
            columns.append([annotate(fr.render(traj.state[k], trail=traj.com[:k + 1]),
                                     top_left=label + [f"t {traj.time[k]:.2f} s"])
                            for k in range(frames)])
    images = [np.concatenate(pair, axis=1) for pair in zip(*columns)]
    out.parent.mkdir(parents=True, exist_ok=True)
    write_gif(out, images, fps=fps)
    return out
