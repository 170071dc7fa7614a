"""The analytic model's ways to score a gait: scipy solve_ivp, the analytic and kinematic backends.

Rows (per gait, n = 6 snake, default Robot and Controller):

* ``solve_ivp``: the analytic eq. 4 closed loop by
  :func:`snakemj.engine.analytic_backend.simulate_ivp` (scipy DOP853, rtol 1e-6, atol 1e-9;
  warm start, settle, one measured cycle), one gait at a time;
* ``analytic``: ``evaluate(backend="analytic")`` (batched fixed-step RK4 in numpy);
* ``kinematic``: ``evaluate(backend="kinematic")`` (perfect tracking).

Each on the single-gait probes and on a seeded sample of the report's grid as one batch
(:class:`_bench_methods.Gaits`; solve_ivp on the first 4 sample gaits only), with the errors
against the analytic model at TIGHT (``benchmark_tight.py``; ``--quick`` uses MuJoCo viscous
at TIGHT instead). ``scripts/benchmark.py`` puts these rows in its table beside MuJoCo's.

Usage: ``python scripts/benchmark_analytic.py [--seed S] [--repeats N] [--quick] [--out DIR]``;
the results go to ``renders/benchmarks/benchmark_analytic.{md,json}`` unless ``--out`` names
another folder.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

import _bench as bench
import _bench_methods as methods
import benchmark_tight as tight
from _bench import Clock
from _bench_methods import OMEGAS, Gaits, Plan, Rows
from snakemj.engine import analytic_backend
from snakemj.engine.evaluate import evaluate
from snakemj.engine.evaluation import Evaluation
from snakemj.params import Controller, Robot, Simulation

IVP_RTOL, IVP_ATOL = 1e-6, 1e-9


def run_ivp(gaits: np.ndarray, robot: Robot, sim: Simulation) -> tuple[np.ndarray, np.ndarray,
                                                                         np.ndarray]:
    """(B, 2) wall and CPU seconds (warm start included), (B,) power W and speed m/s."""
    sec, power, speed = np.empty((len(gaits), 2)), np.empty(len(gaits)), np.empty(len(gaits))
    for b, g in enumerate(gaits):
        clock = Clock()
        start = analytic_backend.warm_start(g[None, :], robot, Controller())
        y0 = (start[0] if isinstance(start, tuple) else start)[0]  # (y0, ratio) or y0
        out = analytic_backend.simulate_ivp(g, y0, robot, controller=Controller(),
                                            t_measure=sim.settle_time, cycles=1,
                                            rtol=IVP_RTOL, atol=IVP_ATOL)
        sec[b] = clock.read()
        power[b], speed[b] = out["power"], out["speed"]
    return sec, power, speed


def analytic_rows(gaits: Gaits, plan: Plan, rows: Rows, robot: Robot, sim: Simulation) -> None:
    """The solve_ivp, analytic and kinematic rows (all against the analytic reference)."""
    probes, sample = gaits.probes, gaits.sample
    ivp_set = np.concatenate([probes, sample[:plan.ivp_sample]])
    ivp_t, ivp_p, ivp_v = run_ivp(ivp_set, robot, sim)
    k = len(OMEGAS)
    rows.add(f"solve_ivp DOP853 rtol {IVP_RTOL:g}", "-", ivp_t[:k],
             ivp_t[k:].mean(axis=0) if plan.ivp_sample else None, plan.ivp_sample,
             (ivp_p[:k], ivp_v[:k], ivp_p[k:], ivp_v[k:]), "analytic")
    for backend in ("analytic", "kinematic"):
        probe_t, probe_ev = methods.probe_runs(
            lambda i: evaluate(probes[i:i + 1], backend=backend), plan)
        probe_ev = Evaluation.concatenate(probe_ev)
        sample_t, sev = bench.per_gait(lambda: evaluate(sample, backend=backend), len(sample))
        rows.add(f"{backend} backend", "-", probe_t, sample_t, len(sample),
                 (probe_ev.power, probe_ev.speed, sev.power, sev.speed), "analytic", status=sev)


def main(argv: list[str] | None = None) -> int:
    args, plan = methods.setup(__doc__, argv)
    t0 = time.perf_counter()
    log = bench.stamped_log(t0)
    robot, sim = Robot(), Simulation()
    gaits = Gaits.draw(plan, args.seed)
    load_start = os.getloadavg()
    log("warm-up (compile and calibrate each model)")
    methods.warm_up(gaits.probes)
    log("tight references")
    # Under --quick MuJoCo viscous at TIGHT stands in for the analytic model.
    refs = tight.tight_references(gaits, plan, log,
                                  grounds=() if plan.analytic_tight else ("viscous",))
    rows = Rows(refs["ref"], gaits.error_probes)
    log("analytic: solve_ivp, analytic and kinematic backends")
    analytic_rows(gaits, plan, rows, robot, sim)
    result = {**methods.header(plan, args.seed, gaits, load_start), **tight.as_json(refs),
              "rows": rows.rows, "wall_s": time.perf_counter() - t0}
    text = "\n".join(methods.preamble(result) + methods.main_table(rows.rows) + [""]
                     + methods.status_notes(rows.rows) + tight.notes(result))
    bench.write_outputs("benchmark_analytic", text + f"\n\n(benchmark wall time "
                        f"{result['wall_s']:.0f} s)", result, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
