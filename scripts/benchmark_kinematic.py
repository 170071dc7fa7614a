"""CPU cost of the perfect-tracking (``kinematic``) model: compiled kernels against numpy.

The reference-front stages of ``snakemj reproduce`` run the kinematic model on about 720000
gaits. Its compiled kernels (:mod:`snakemj.physics.native`: the model's coefficients and
measurement row by row, the orbit's Newton shooting) have numpy twins that run when no C
compiler is found. Timed here, in CPU seconds of this process (one thread), on

* ``grid``: the report's 9000-gait grid in batches of 240 (the budget study's NSGA-II asks
  for 5 seeds x 48 gaits per process and generation);
* ``random``: 2048 gaits drawn uniformly over the report's bounds, the same batches;

with the kernels ``compiled`` and ``numpy``, interleaved within each repeat; medians over
the repeats, and the ratio numpy / compiled as the median of the per-repeat ratios. The two
forms' power and speed are compared gait by gait. The same for the warm start of the
closed-loop backends (the orbit of the PD loop, :func:`snakemj.engine.analytic_backend.warm_start`)
on the first 480 random gaits in batches of 48, compared by their start states.

It then splits one budget-study NSGA-II run (5 seeds x 48 x ``--generations``, compiled
kernels) into the model's CPU time and the rest (pymoo's own Python).

Usage: ``python scripts/benchmark_kinematic.py [--repeats 3] [--generations 40] [--quick]
[--out DIR]``;
the results go to ``renders/benchmarks/benchmark_kinematic.{md,json}``.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import time

import numpy as np

import _bench as bench
from snakemj.engine.analytic_backend import warm_start
from snakemj.engine.evaluate import evaluate
from snakemj.engine.machine import MachineMeter
from snakemj.params import Controller, Robot, SearchSpace
from snakemj.physics import native
from snakemj.study import budget

BATCH = 240  # 5 seeds x 48: one budget process's request per generation
WARM_BATCH, WARM_GAITS = 48, 480


def gait_sets(size: int | None = None) -> dict[str, np.ndarray]:
    """The grid and the random draw, each cut to its first ``size`` gaits where given."""
    space = SearchSpace()
    lo = np.radians([space.alpha_deg[0], space.beta_deg[0]])
    hi = np.radians([space.alpha_deg[1], space.beta_deg[1]])
    rng = np.random.default_rng(0)
    random = np.c_[rng.uniform(lo[0], hi[0], 2048), rng.uniform(lo[1], hi[1], 2048),
                   rng.uniform(space.omega[0], space.omega[1], 2048)]
    return {"grid": bench.report_grid()[:size], "random": random[:size]}


def _form(compiled: bool) -> contextlib.AbstractContextManager:
    """The kernels' form for a block: ``compiled`` as built, else every kernel in numpy."""
    return contextlib.nullcontext() if compiled else native.numpy_kernels()


def run(gaits: np.ndarray, robot: Robot, compiled: bool) -> tuple[float, np.ndarray]:
    """CPU s for the gaits in batches of BATCH, and their (power, speed) (B, 2)."""
    with _form(compiled):
        t0 = time.process_time()
        parts = [evaluate(gaits[i:i + BATCH], robot, backend="kinematic", batch_size=256,
                          nthread=1) for i in range(0, len(gaits), BATCH)]
        cpu = time.process_time() - t0
    return cpu, np.concatenate([np.c_[e.power, e.speed] for e in parts])


def run_warm(gaits: np.ndarray, robot: Robot, compiled: bool) -> tuple[float, np.ndarray]:
    """CPU s of the PD loop's warm start in batches of WARM_BATCH, and the start states."""
    with _form(compiled):
        t0 = time.process_time()
        parts = [warm_start(gaits[i:i + WARM_BATCH], robot, Controller())[0]
                 for i in range(0, len(gaits), WARM_BATCH)]
        cpu = time.process_time() - t0
    return cpu, np.concatenate(parts)


def nsga2_split(generations: int) -> dict:
    """CPU s of one 5-seed budget NSGA-II run: in the model, and in total."""
    robot, spent = Robot(), [0.0]

    def objective(X):
        t0 = time.process_time()
        e = evaluate(X, robot, backend="kinematic", batch_size=256)
        spent[0] += time.process_time() - t0
        return e.power, e.speed

    t0 = time.process_time()
    budget.nsga2_histories(objective, seeds=range(5), pop_size=48, n_gen=generations)
    total = time.process_time() - t0
    return {"generations": generations, "gaits": 5 * 48 * generations, "cpu_s": total,
            "model_cpu_s": spent[0], "model_share": spent[0] / total}


def markdown(result: dict, load: float) -> list[str]:
    """The Markdown report's lines."""
    machine, split = result["machine"], result["nsga2"]
    lines = ["# Perfect-tracking model: compiled kernels against numpy", "",
             (f"CPU ms per gait (one thread), batches of {BATCH}, median of {result['repeats']} "
              f"interleaved repeats; ratio = median of the per-repeat numpy / compiled ratios; "
              f"agreement on the first batch. Host: {os.cpu_count()} CPUs, load average "
              f"{load:.2f} before the first run, steal {machine['steal_share'] or 0:.1%}."), "",
             "| gaits | compiled ms/gait | numpy ms/gait | numpy / compiled | power rel diff | "
             "speed diff m/s |", "|---|---|---|---|---|---|"]
    for name, s in result["sets"].items():
        lines.append(f"| {name} ({s['gaits']}) | {s['compiled_ms']:.3f} | {s['numpy_ms']:.3f} | "
                     f"{s['ratio']:.2f} | {s['power_rel']:.1e} | {s['speed_abs']:.1e} |")
    w = result["warm_start"]
    lines.append(f"| warm start, PD loop ({w['gaits']}, batches of {w['batch']}) | "
                 f"{w['compiled_ms']:.3f} | {w['numpy_ms']:.3f} | {w['ratio']:.2f} | "
                 f"start state {w['state_max_abs_diff']:.1e} | - |")
    lines += ["", (f"Budget-study NSGA-II, 5 seeds x 48 x {split['generations']} generations "
                   f"({split['gaits']} gaits, compiled): {split['cpu_s']:.1f} CPU s, of which the "
                   f"model {split['model_cpu_s']:.1f} s ({split['model_share']:.0%}); the rest is "
                   f"pymoo's own Python ({1e3 * (split['cpu_s'] - split['model_cpu_s']) / (5 * split['generations']):.1f} "
                   f"ms per run and generation).")]
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--generations", type=int, default=40)
    bench.add_options(p, repeats=3)
    args = bench.parse(p, argv)
    if not native.available():
        raise SystemExit("the compiled kernels are unavailable: nothing to compare")
    if args.quick:
        args.generations = 2
    robot, sets = Robot(), gait_sets(BATCH if args.quick else None)
    warm_gaits = sets["random"][:WARM_BATCH if args.quick else WARM_GAITS]
    warm = {"compiled": [], "numpy": []}
    load = os.getloadavg()[0]
    meter = MachineMeter()
    cpu = {name: {"compiled": [], "numpy": []} for name in sets}
    agreement = {}
    run(sets["random"][:BATCH], robot, True)  # build and load the kernels outside the timing
    for r in range(args.repeats):
        for name, gaits in sets.items():
            out = {}
            for form in ("compiled", "numpy"):
                cpu[name][form].append(run(gaits, robot, form == "compiled")[0] / len(gaits))
                out[form] = run(gaits[:BATCH], robot, form == "compiled")[1] if r == 0 else None
            if r == 0:
                c, n = out["compiled"], out["numpy"]
                agreement[name] = {"power_rel": float(np.nanmax(np.abs(c[:, 0] / n[:, 0] - 1))),
                                   "speed_abs": float(np.nanmax(np.abs(c[:, 1] - n[:, 1])))}
            print(f"repeat {r} {name}: compiled {cpu[name]['compiled'][-1] * 1e3:.3f}, numpy "
                  f"{cpu[name]['numpy'][-1] * 1e3:.3f} CPU ms/gait", flush=True)
        states = {}
        for form in ("compiled", "numpy"):
            seconds, states[form] = run_warm(warm_gaits, robot, form == "compiled")
            warm[form].append(seconds / len(warm_gaits))
        warm_diff = float(np.max(np.abs(states["compiled"] - states["numpy"])))
    split = nsga2_split(args.generations)
    machine = {**meter.read(), "load_before": load}
    result = {"batch": BATCH, "repeats": args.repeats, "machine": machine, "sets": {}}
    for name, gaits in sets.items():
        c, n = cpu[name]["compiled"], cpu[name]["numpy"]
        result["sets"][name] = {
            "gaits": len(gaits), "compiled_ms": 1e3 * statistics.median(c),
            "numpy_ms": 1e3 * statistics.median(n),
            "ratio": statistics.median(b / a for a, b in zip(c, n)), **agreement[name]}
    result["warm_start"] = {
        "gaits": len(warm_gaits), "batch": WARM_BATCH,
        "compiled_ms": 1e3 * statistics.median(warm["compiled"]),
        "numpy_ms": 1e3 * statistics.median(warm["numpy"]),
        "ratio": statistics.median(b / a for a, b in zip(warm["compiled"], warm["numpy"])),
        "state_max_abs_diff": warm_diff}
    result["nsga2"] = split
    lines = markdown(result, load)
    bench.write_outputs("benchmark_kinematic", "\n".join(lines), result, args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
