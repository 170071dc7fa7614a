"""Cost and step convergence of the MuJoCo ``coulomb`` ground (Coulomb friction).

1. **Cost against ``contact``**: one seeded sample of the report's 9000-point grid,
   evaluated on one thread on the ``contact`` ground (its warm start from the viscous
   orbit, its per-gait step from the power error model at ``power_rtol`` 5e-4) and on the
   ``coulomb`` ground (the default: the orbit search of :mod:`snakemj.engine.mujoco_coulomb_orbit`
   from the perfect-tracking model's coarse orbit, its last half cycle the measurement,
   and the step control; and, for comparison and each at the planned step, the same
   search, the search measured by a plain run after it, the search from rest and a plain
   run from rest), in that order within each repeat. Cost is the process's
   CPU time (one thread: the wall time also counts what the host's other jobs take); the
   median ratio is the cost of a grid gait on coulomb as a multiple of one on contact.
2. **The same power accuracy**: the sample on coulomb at its planned step (at most the
   ground's largest step, ``max_step()``: 1.42 ms for the report's robot) against the same
   gaits at a quarter of that, for both friction cases: the power and
   speed errors and the share of gaits above the contact ground's 5e-4 target, and the
   power errors with the step control (the default).
3. **Step convergence**: power and speed of a few gaits (alpha 30 deg, beta 60 deg at
   omega 0.5 and 2 rad/s, and two more across the bounds) for both friction pairs
   (mu_t, mu_n) = (0.1, 1.0) and the default (0.11, 0.20), at steps from the ground's
   largest down to 0.22 ms.

The sample is one engine batch (256 gaits) by default: a gait's cost varies several-fold
across the grid (its half period, 0.6-6.3 s, and its orbit search's length), so a small
sample misjudges the mean (docs/performance.md gives both).

Usage: ``python scripts/benchmark_coulomb.py [--gaits 256] [--repeats 1] [--seed 0]
[--quick] [--out DIR]``; the results go to ``renders/benchmarks/benchmark_coulomb.{md,json}``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

import numpy as np

import _bench as bench
from snakemj.engine import mujoco_backend
from snakemj.engine.analytic_backend import cold_start
from snakemj.engine.backends import MujocoCoulomb, Start
from snakemj.engine.evaluate import DEFAULT_BATCH, batch_plan, evaluate, evaluate_batch
from snakemj.engine.evaluation import Evaluation
from snakemj.engine.setup import Setup
from snakemj.engine.timings import Timings, collecting
from snakemj.params import Robot, Simulation

STEPS_MS = (1.25, 0.875, 0.4375, 0.21875)  # ms, the convergence ladder below the largest step
PROBES_DEG = ((30, 60, 0.5), (30, 60, 2.0), (60, 120, 5.0), (10, 30, 1.0))
FRICTIONS = ((0.1, 1.0), (0.11, 0.20))  # (mu_t, mu_n)


def gaits_deg(rows) -> np.ndarray:
    """(k, 3) gait array of (alpha deg, beta deg, omega rad/s) rows."""
    return np.array([[np.radians(a), np.radians(b), w] for a, b, w in rows])


class SearchFromRest(MujocoCoulomb):
    """The orbit search started at rest with H = -I, not on the perfect-tracking orbit."""

    def start(self, gaits):
        s = self.setup
        return Start(cold_start(gaits, s.robot), np.full(len(gaits), self.max_step()))


class MeasuredAfterSearch(MujocoCoulomb):
    """The search's maps unmetered, and the measurement a plain run (settle, then a half
    cycle) from its result, as before the last map was the measurement."""

    def run(self, gaits, start, *, nthread):
        s = self.setup
        out = mujoco_backend.simulate(gaits, start.state, s.robot, ground=self.ground,
                                      controller=s.controller, sim=s.sim,
                                      nthread=min(nthread, len(gaits)), max_dt=start.max_dt,
                                      orbit_jacobian=start.orbit_jacobian,
                                      metered_search=False)
        out["unstable"] = out["unstable"] | out["failed"]
        return out


def timed(gaits: np.ndarray, robot: Robot, ground: str, sim: Simulation,
          step_control: bool = False, variant: type[MujocoCoulomb] | None = None,
          timings: Timings | None = None) -> tuple[float, Evaluation]:
    """Wall s of one evaluation on one thread, and its result.

    ``variant``: a subclass of the coulomb ground's backend, run batch by batch as
    :func:`evaluate` runs its batches (:func:`evaluate_batch` with ``backend=``).
    """
    t0 = time.perf_counter()
    if variant is None:
        ev = evaluate(gaits, robot, ground=ground, sim=sim, nthread=1,
                      step_control=step_control, timings=timings)
        return time.perf_counter() - t0, ev
    setup = Setup(robot=robot, sim=sim, ground=ground)
    model = variant(setup)
    batches = batch_plan(gaits, model, DEFAULT_BATCH)
    with collecting(timings or Timings()):
        parts = [evaluate_batch(gaits[idx], setup=setup, nthread=1, step_control=step_control,
                                backend=model) for idx in batches]
    ev = Evaluation.concatenate(parts).take(np.argsort(np.concatenate(batches)))
    return time.perf_counter() - t0, ev


def _summary(wall: float, cpu: float, ev: Evaluation, maps: int) -> dict:
    status, counts = np.unique(ev.status, return_counts=True)
    return {"wall_s": wall, "cpu_s": cpu, "per_gait_s": cpu / len(ev),
            "mean_cycles": float(ev.cycles.mean()), "search_half_cycles": maps / len(ev),
            "status": {str(s): int(c) for s, c in zip(status, counts)}}


def cost(sample: np.ndarray, repeats: int, log) -> dict:
    """CPU and wall s of the sample on contact and coulomb (three starts), interleaved."""
    runs = {"contact": ("contact", Simulation(), None, False),
            "coulomb": ("coulomb", Simulation(), None, True),
            "coulomb_planned_step": ("coulomb", Simulation(), None, False),
            "coulomb_measured_after_search": ("coulomb", Simulation(), MeasuredAfterSearch,
                                              False),
            "coulomb_search_from_rest": ("coulomb", Simulation(), SearchFromRest, False),
            "coulomb_from_rest": ("coulomb", Simulation(warm_start=False), None, False)}
    cpus: dict[str, list[float]] = {k: [] for k in runs}
    last: dict[str, dict] = {}
    for r in range(repeats):
        for name, (ground, sim, variant, control) in runs.items():
            timings = Timings()
            c0 = time.process_time()
            wall, ev = timed(sample, Robot(), ground, sim, step_control=control,
                             variant=variant, timings=timings)
            cpu = time.process_time() - c0
            cpus[name].append(cpu)
            last[name] = {"ev": ev, "wall": wall,
                          "maps": timings.counts.get("orbit half cycles", 0)}
            log(f"repeat {r}: {name} {cpu:.1f} CPU s, {wall:.1f} s wall "
                f"({cpu / len(sample):.2f} CPU s per gait)")
    out = {name: _summary(last[name]["wall"], float(np.median(c)), last[name]["ev"],
                          last[name]["maps"]) for name, c in cpus.items()}
    for name in runs:
        ratios = [a / b for a, b in zip(cpus[name], cpus["contact"])]
        out[name]["ratio_to_contact"] = float(np.median(ratios))
        out[name]["ratio_range"] = [float(min(ratios)), float(max(ratios))]
    coulomb = last["coulomb_planned_step"]["ev"]
    out["energy_balance_max_rel"] = float(np.nanmax(np.abs(coulomb.dissipated / coulomb.power - 1.0)))
    return out


def accuracy(sample: np.ndarray, log) -> dict:
    """Power and speed errors of the default step on coulomb against a quarter of it.

    For both friction cases; the speed error leaves out gaits slower than 1 % of the
    sample's fastest (a relative error of a speed near zero says nothing).
    """
    out = {}
    for friction in ("sliding", "rolling"):
        robot = Robot(friction=friction)
        fine = Simulation(max_timestep=largest_step(robot) / 4)
        _, ref = timed(sample, robot, "coulomb", fine)
        _, ev = timed(sample, robot, "coulomb", Simulation())
        _, controlled = timed(sample, robot, "coulomb", Simulation(), step_control=True)
        ok = (ev.status == "ok") & (ref.status == "ok")
        dc = np.abs(controlled.power / ref.power - 1.0)[ok & (controlled.status == "ok")]
        dp = np.abs(ev.power / ref.power - 1.0)[ok]
        moving = ok & (np.abs(ref.speed) >= 0.01 * np.abs(ref.speed).max())
        dv = np.abs(ev.speed / ref.speed - 1.0)[moving]
        log(f"accuracy {friction}: {ok.sum()} of {len(ok)} gaits steady at both steps, power "
            f"{dp.max():.1e} max, speed {dv.max():.1e} max")
        out[friction] = {
            "reference_timestep_s": fine.max_timestep, "gaits_compared": int(ok.sum()),
            "power_rel_err_max": float(dp.max()), "power_rel_err_median": float(np.median(dp)),
            "power_share_above_target": float((dp > Simulation().power_rtol).mean()),
            "step_control_power_rel_err_max": float(dc.max()),
            "step_control_power_rel_err_median": float(np.median(dc)),
            "step_control_share_above_target": float((dc > Simulation().power_rtol).mean()),
            "speed_gaits_compared": int(moving.sum()),
            "speed_rel_err_max": float(dv.max()), "speed_rel_err_median": float(np.median(dv))}
    return out


def largest_step(robot: Robot) -> float:
    """The coulomb ground's largest step for ``robot``, s (its servo bounds it)."""
    return Setup(robot=robot, ground="coulomb").make_backend().max_step()


def convergence(log, steps_ms=STEPS_MS) -> list[dict]:
    """Power and speed of the probe gaits at the ground's largest step and each step of the
    ladder, both friction pairs."""
    rows = []
    G = gaits_deg(PROBES_DEG)
    for mu_t, mu_n in FRICTIONS:
        robot = Robot(mu_t=mu_t, mu_n=mu_n)
        for dt_ms in (largest_step(robot) * 1e3, *steps_ms):
            sim = dataclasses.replace(Simulation(), max_timestep=dt_ms * 1e-3)
            wall, ev = timed(G, robot, "coulomb", sim)
            log(f"mu ({mu_t}, {mu_n}) dt {dt_ms} ms: {wall:.1f} s")
            for i, g in enumerate(PROBES_DEG):
                rows.append({"mu_t": mu_t, "mu_n": mu_n, "alpha_deg": g[0], "beta_deg": g[1],
                             "omega": g[2], "timestep_ms": round(dt_ms, 4), "power": float(ev.power[i]),
                             "speed": float(ev.speed[i]), "dissipated": float(ev.dissipated[i]),
                             "status": str(ev.status[i]), "cycles": float(ev.cycles[i])})
    return rows


def markdown(result: dict) -> str:
    """The results as a short Markdown report."""
    c, a = result["cost"], result["accuracy"]
    lines = ["# Coulomb ground: cost and step convergence", "",
             f"Sample: {result['sample']} gaits of the report's grid (seed {result['seed']}), "
             "one thread, default settings; cost as CPU s (median over "
             f"{result['repeats']} interleaved repeats; the ratio is the median of the "
             "per-repeat ratios, its range in brackets).", "",
             "| run | CPU s per gait | orbit search: MuJoCo half cycles per gait | "
             "mean measured cycles | status | ratio to contact |",
             "|---|---|---|---|---|---|"]
    for name in ("contact", "coulomb", "coulomb_planned_step", "coulomb_measured_after_search",
                 "coulomb_search_from_rest", "coulomb_from_rest"):
        r = c[name]
        lo, hi = r["ratio_range"]
        lines.append(f"| {name} | {r['per_gait_s']:.2f} | {r['search_half_cycles']:.2f} | "
                     f"{r['mean_cycles']:.2f} | {r['status']} | "
                     f"{r['ratio_to_contact']:.2f} [{lo:.2f}, {hi:.2f}] |")
    lines += ["", "coulomb (the default settings): the search starts on the perfect-tracking "
              "model's coarse orbit with the inverse of its differenced Jacobian, its last half "
              "cycle, the first to pass the steady test, is the measurement (counted in both "
              "columns), and the gaits whose energy balance misses 5e-4 are evaluated again at "
              "smaller steps (step control; its half-cycle count includes the second "
              "evaluations). The other coulomb rows keep every gait at its planned step "
              "(`step_control=False`): coulomb_planned_step: the same search; "
              "coulomb_measured_after_search: the same search, then a plain run (settle, one "
              "half cycle) measures from its result; coulomb_search_from_rest: at rest with "
              "H = -I; coulomb_from_rest: no search (measured from rest)."]
    lines += ["", f"Energy balance on coulomb_planned_step (|dissipated / power - 1|, max): "
                  f"{c['energy_balance_max_rel']:.1e}.", "",
              "Planned step against a quarter of it (power: every gait steady at both; speed: "
              "those faster than 1 % of the fastest):", ""]
    for friction, r in a.items():
        lines.append(
            f"- {friction} ({r['gaits_compared']} gaits): power {r['power_rel_err_max']:.1e} max "
            f"({r['power_rel_err_median']:.1e} median; "
            f"{100 * r['power_share_above_target']:.0f} % above the 5e-4 target), speed "
            f"{r['speed_rel_err_max']:.1e} max ({r['speed_rel_err_median']:.1e} median, "
            f"{r['speed_gaits_compared']} gaits); with step control (the default): power "
            f"{r['step_control_power_rel_err_max']:.1e} max "
            f"({r['step_control_power_rel_err_median']:.1e} median; "
            f"{100 * r['step_control_share_above_target']:.1f} % above).")
    lines += ["",
              "## Step convergence", "",
              "| mu_t, mu_n | gait (deg, deg, rad/s) | dt ms | power W | speed m/s | status |",
              "|---|---|---|---|---|---|"]
    for r in result["convergence"]:
        lines.append(f"| {r['mu_t']}, {r['mu_n']} | {r['alpha_deg']}, {r['beta_deg']}, "
                     f"{r['omega']} | {r['timestep_ms']} | {r['power']:.6f} | {r['speed']:.6f} | "
                     f"{r['status']} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--gaits", type=int, default=256, help="grid gaits in the sample")
    p.add_argument("--seed", type=int, default=0)
    bench.add_options(p, repeats=1)
    args = bench.parse(p, argv)
    n = 2 if args.quick else args.gaits  # --quick: two gaits, two steps of the ladder
    sample = bench.grid_sample(n, args.seed)
    log = lambda msg: print(msg, file=sys.stderr, flush=True)  # noqa: E731
    evaluate(sample[:1], ground="coulomb", nthread=1)  # compile and warm up both models
    evaluate(sample[:1], ground="contact", nthread=1)
    result = {"sample": n, "seed": args.seed, "repeats": args.repeats,
              "cost": cost(sample, args.repeats, log), "accuracy": accuracy(sample, log),
              "convergence": convergence(log, STEPS_MS[:2] if args.quick else STEPS_MS)}
    bench.write_outputs("benchmark_coulomb", markdown(result), result, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
