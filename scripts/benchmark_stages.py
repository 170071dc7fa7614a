"""Wall time of independent surrogate stages: one after another, or over processes.

NSGA-II on the cubic surrogate (the pipeline's PA, the budget study's PA on every grid, the
parametrization study's seeds) spends its time in pymoo's own Python, one core at a time.
:func:`snakemj.pipeline.parallel.run_stages` gives the stages the cache lacks to worker
processes. Timed here on the budget study's PA jobs (population 100, 250 generations, the
front re-simulated on the perfect-tracking model) on the surrogate of the kinematic model's
30 x 30 x 10 grid, one seed per job, interleaved within each repeat and each run on an empty
cache:

* ``one process``: ``workers=1``, the stages one after another in this process;
* ``processes``: ``workers=2`` (started by ``spawn``, their start-up included).

Every run's results are checked equal to the one-process run's. Wall times (the point is
using both cores), medians over the repeats; the speed-up is the median of the per-repeat
ratios.

Usage: ``python scripts/benchmark_stages.py [--jobs 6] [--repeats 3] [--quick] [--out DIR]``; the
results go to ``renders/benchmarks/benchmark_stages.{md,json}``.
"""

from __future__ import annotations

import argparse
import functools
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

import _bench as bench
from snakemj.engine.evaluate import evaluate
from snakemj.engine.machine import MachineMeter
from snakemj.params import Robot
from snakemj.pipeline.parallel import Job, pa_job, run_stages
from snakemj.pipeline.reference_study import StageContext
from snakemj.study.budget import grid_spec

POP, GEN = 100, 250  # the pipeline's PA
QUICK_POP, QUICK_GEN = 12, 3  # --quick


def jobs_for(n: int, pop: int = POP, gen: int = GEN) -> list[Job]:
    spec = grid_spec((30, 30, 10))
    robot = Robot()
    e = evaluate(spec.gaits(), robot, backend="kinematic")
    objectives = np.stack([e.power, e.speed], axis=-1).reshape(spec.shape + (2,))
    return [Job("budget-pa", f"PA seed {seed}", {"seed": seed},
                functools.partial(pa_job, spec.axes, objectives, method="convolution", pop=pop,
                                  gen=gen, seed=seed, v_max=7.5, space=spec.extent, robot=robot))
            for seed in range(n)]


def run(jobs: list[Job], workers: int) -> tuple[float, list[dict]]:
    with tempfile.TemporaryDirectory() as cache:
        ctx = StageContext(config=None, cache=Path(cache), timings={},
                           report=lambda *a: None, nthread=workers)
        t0 = time.perf_counter()
        out = run_stages(ctx, jobs, workers)
        return time.perf_counter() - t0, out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--jobs", type=int, default=6)
    bench.add_options(p, repeats=3)
    args = bench.parse(p, argv)
    pop, gen = (QUICK_POP, QUICK_GEN) if args.quick else (POP, GEN)
    if args.quick:
        args.jobs = 2
    jobs = jobs_for(args.jobs, pop, gen)
    ways = {"one process": 1, "processes": 2}
    walls: dict[str, list[float]] = {w: [] for w in ways}
    load = os.getloadavg()[0]  # the host's other work, as the runs start
    meter = MachineMeter()
    for r in range(args.repeats):
        ref = None
        for way, workers in ways.items():
            wall, out = run(jobs, workers)
            ref = out if ref is None else ref
            if out != ref:
                raise SystemExit(f"{way}: results differ from the one-process run's")
            walls[way].append(wall)
            print(f"repeat {r}: {way} {wall:.1f} s", flush=True)
    machine = {**meter.read(), "load_before": load}
    speedup = statistics.median(a / b for a, b in zip(walls["one process"], walls["processes"]))
    result = {"jobs": args.jobs, "pop_size": pop, "generations": gen, "grid": [30, 30, 10],
              "repeats": args.repeats, "cpus": os.cpu_count(), "machine": machine,
              "wall_s": {w: statistics.median(v) for w, v in walls.items()},
              "speedup": speedup}
    lines = ["# Surrogate stages: one process or two", "",
             (f"{args.jobs} PA stages (NSGA-II {pop} x {gen} on the surrogate of the kinematic "
              f"30 x 30 x 10 grid, front re-simulated), each run on an empty cache; wall s, "
              f"median of {args.repeats} interleaved repeats; speed-up = median of the "
              f"per-repeat ratios. Results equal in every run. Host: {result['cpus']} CPUs, "
              f"load average {load:.2f} before the first run, steal "
              f"{machine['steal_share'] or 0:.1%}."), "",
             "| way | wall s |", "|---|---|"]
    lines += [f"| {w} | {result['wall_s'][w]:.1f} |" for w in ways]
    lines += ["", f"Two processes over one: {speedup:.2f}x."]
    bench.write_outputs("benchmark_stages", "\n".join(lines), result, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
