"""Wall time of the budget study's NSGA-II runs on the perfect-tracking model: threads or processes.

The budget stage of ``snakemj reproduce`` runs NSGA-II on the kinematic model for many seeds
at once (:func:`snakemj.study.budget.nsga2_histories`, every seed's offspring in one batch per
generation). Two ways to use two cores are timed here on the same seeds and generations,
interleaved within each repeat:

* ``threads``: one process, each generation's batch split over 2 threads (the stage before);
* ``processes``: the seeds split over 2 processes (:func:`snakemj.study.budget.nsga2_histories_parallel`,
  the stage now), each with a one-thread model;
* ``one core``: one process, one thread, as the floor both are measured against.

Every run's histories are checked equal to the one-core run's, bit for bit. The figures are
wall times (the point is using both cores), as medians over the repeats, and the ratios are
medians of the per-repeat ratios, so a host whose speed drifts over the hour moves them less.

Usage: ``python scripts/benchmark_budget.py [--seeds 10] [--gen 40] [--repeats 3] [--quick]
[--out DIR]``;
the results go to ``renders/benchmarks/benchmark_budget.{md,json}``.
"""

from __future__ import annotations

import argparse
import functools
import os
import statistics
import time

import numpy as np

import _bench as bench
from snakemj.engine.machine import MachineMeter
from snakemj.params import Robot
from snakemj.pipeline.reference_study import kinematic_objective
from snakemj.study.budget import nsga2_histories, nsga2_histories_parallel

POP = 48  # the report's population


def run(way: str, seeds: list[int], n_gen: int) -> tuple[float, list]:
    """Wall s of one budget run of ``way`` and its histories."""
    make = functools.partial(kinematic_objective, Robot(), nthread=1)
    t0 = time.perf_counter()
    if way == "one core":
        out = nsga2_histories(make(), seeds=seeds, pop_size=POP, n_gen=n_gen)
    elif way == "threads":
        out = nsga2_histories(kinematic_objective(Robot(), nthread=2), seeds=seeds,
                              pop_size=POP, n_gen=n_gen)
    else:
        out = nsga2_histories_parallel(make, seeds=seeds, workers=2, pop_size=POP, n_gen=n_gen)
    return time.perf_counter() - t0, out


def same(a: list, b: list) -> bool:
    return all(np.array_equal(x.power, y.power) and np.array_equal(x.speed, y.speed)
               for ha, hb in zip(a, b, strict=True) for x, y in zip(ha, hb, strict=True))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--gen", type=int, default=40, help="generations per run")
    bench.add_options(p, repeats=3)
    args = bench.parse(p, argv)
    if args.quick:
        args.seeds, args.gen = 2, 2
    seeds = list(range(args.seeds))
    ways = ("one core", "threads", "processes")
    walls: dict[str, list[float]] = {w: [] for w in ways}
    run("one core", seeds[:1], 2)  # compile the kernel, warm the caches
    load = os.getloadavg()[0]  # the host's other work, as the run starts
    meter = MachineMeter()
    for r in range(args.repeats):
        ref = None
        for way in ways:
            wall, hist = run(way, seeds, args.gen)
            ref = hist if ref is None else ref
            if not same(ref, hist):
                raise SystemExit(f"{way}: histories differ from the one-core run's")
            walls[way].append(wall)
            print(f"repeat {r}: {way} {wall:.1f} s", flush=True)
    machine = {**meter.read(), "load_before": load}
    sims = args.seeds * POP * args.gen
    result = {"seeds": args.seeds, "generations": args.gen, "pop_size": POP,
              "simulations": sims, "repeats": args.repeats, "cpus": os.cpu_count(),
              "machine": machine,
              "wall_s": {w: statistics.median(v) for w, v in walls.items()},
              "speedup_over_one_core": {
                  w: statistics.median(a / b for a, b in zip(walls["one core"], v))
                  for w, v in walls.items()},
              "processes_over_threads": statistics.median(
                  a / b for a, b in zip(walls["threads"], walls["processes"]))}
    lines = ["# Budget study: NSGA-II on the kinematic model, threads or processes", "",
             (f"{args.seeds} seeds x {args.gen} generations x population {POP} = {sims} "
              f"simulations per run; wall s, median of {args.repeats} interleaved repeats; "
              f"speed-up = median of the per-repeat ratios to one core. Histories equal bit "
              f"for bit in every run. Host: {result['cpus']} CPUs, load average "
              f"{load:.2f} before the first run, steal {machine['steal_share'] or 0:.1%}."), "",
             "| way | wall s | speed-up over one core |", "|---|---|---|"]
    for w in ways:
        lines.append(f"| {w} | {result['wall_s'][w]:.1f} | "
                     f"{result['speedup_over_one_core'][w]:.2f} |")
    lines += ["", f"Processes over threads: {result['processes_over_threads']:.2f}x."]
    bench.write_outputs("benchmark_budget", "\n".join(lines), result, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
