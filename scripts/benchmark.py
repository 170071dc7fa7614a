"""Cost and accuracy of every way snakemj can score a gait, measured side by side in one run.

Rows (per gait, n = 6 snake, default Robot and Controller), each measured by the script of
its part, whose functions this one runs in turn on the same gaits:

* ``benchmark_mujoco.py``: ``bare mj_step`` (the engine's steps, constant ctrl: MuJoCo's
  cost floor), ``python loop`` (mj_step with ctrl set and the sensors read in Python at every
  step) and ``engine 1 thread`` / ``engine 2 threads`` (``evaluate(backend="mujoco",
  nthread=1|2)``) on the viscous and contact grounds, and the machine's own 2-thread ceiling
  (two bare-step processes at once against one) at the start and at the end of the run;
* ``benchmark_analytic.py``: ``solve_ivp`` (the analytic eq. 4 closed loop under scipy
  DOP853, rtol 1e-6, atol 1e-9), the ``analytic`` backend (batched fixed-step RK4 in numpy)
  and the ``kinematic`` backend (perfect tracking);
* ``benchmark_grid.py``: the ``kinematic`` backend on the whole 9000-point grid in one call;
* ``benchmark_breakdown.py``: where the time of one ``evaluate`` call on the sample goes.

Cost is wall time per gait for single gaits at alpha 30 deg, beta 60 deg and omega
0.5, 2 and 5 rad/s (each a batch of one; median over repeats where a run is cheap),
and over a seeded random sample of the report's 9000-point grid evaluated as one
batch; the full-grid figure is that per-gait cost times 9000 (an extrapolation).
Errors are relative to the tight reference (``snakemj.params.TIGHT``) of the same model
(``benchmark_tight.py``, which also reports its cost): MuJoCo at TIGHT on the same ground for
the MuJoCo rows, the analytic model at TIGHT for the others (``--quick`` uses MuJoCo viscous
at TIGHT for those; the exact viscous MJCF agrees with it to ~1e-7). Every first call (model
compilation and calibration) is made before timing.

Usage: ``python scripts/benchmark.py [--seed S] [--repeats N] [--quick] [--out DIR]``; the
results go to ``renders/benchmarks/benchmark.{md,json}`` unless ``--out`` names another folder.
"""

from __future__ import annotations

import os
import sys
import time
from typing import Callable

import _bench as bench
import _bench_methods as methods
import benchmark_analytic as analytic
import benchmark_grid as grid
import benchmark_mujoco as mj
import benchmark_tight as tight
from _bench_methods import Gaits, Plan, Rows
from benchmark_breakdown import all_backends, table
from snakemj.params import Robot, Simulation


def measure_all(plan: Plan, seed: int, log: Callable[[str], None]) -> dict:
    """Run every measurement; returns a JSON-ready dict (see :func:`markdown`)."""
    robot, sim = Robot(), Simulation()
    gaits = Gaits.draw(plan, seed)
    load_start = os.getloadavg()
    log("machine ceiling: the bare step loop in one and in two processes")
    ceiling = [mj.ceilings(plan)]
    log("warm-up (compile and calibrate each model)")
    methods.warm_up(gaits.probes)
    log("tight references")
    refs = tight.tight_references(gaits, plan, log)
    rows = Rows(refs["ref"], gaits.error_probes)
    speedup, steps_info = mj.measure(gaits, plan, rows, robot, sim, log)
    log("analytic: solve_ivp, analytic and kinematic backends")
    analytic.analytic_rows(gaits, plan, rows, robot, sim)
    log(f"kinematic backend on the whole {len(gaits.grid)}-gait grid (measured, not extrapolated)")
    full_grid = grid.full_grid(gaits.grid)
    log("breakdown of evaluate on the sample")
    stages = all_backends(gaits.sample)
    log("machine ceiling again")
    ceiling.append(mj.ceilings(plan))
    return {
        **methods.header(plan, seed, gaits, load_start), **tight.as_json(refs),
        "rows": rows.rows, "thread_speedup_wall": speedup, "machine_ceiling": ceiling,
        "steps": steps_info,
        "breakdown_cpu_s": stages, "full_grid_measured": full_grid,
    }


def markdown(result: dict) -> str:
    """The results as markdown: the main table, speed-ups, step costs and the breakdown."""
    notes = (mj.notes(result) + grid.notes(result) + methods.status_notes(result["rows"])
             + tight.notes(result))
    return "\n".join(methods.preamble(result) + methods.main_table(result["rows"]) + [""]
                     + notes + ["", "Where the time goes (one evaluate call on the sample, "
                                "nthread=1, CPU s):", ""] + table(result["breakdown_cpu_s"]))


def main(argv: list[str] | None = None) -> int:
    args, plan = methods.setup(__doc__, argv)
    t0 = time.perf_counter()
    result = measure_all(plan, args.seed, bench.stamped_log(t0))
    result["wall_s"] = time.perf_counter() - t0
    text = markdown(result) + f"\n\n(benchmark wall time {result['wall_s']:.0f} s)"
    bench.write_outputs("benchmark", text, result, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
