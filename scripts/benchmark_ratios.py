"""The engine's two ratio targets as medians of interleaved repeats, on each ground.

On a shared virtual machine the cost of a step drifts by 10-20 % from one minute to
the next, so a ratio of two figures measured minutes apart (as in the long
``benchmark.py`` run) carries that drift. Here every repeat runs, back to back on the
same seeded sample of the report's grid:

1. the bare ``mj_step`` loop over exactly the steps the engine takes (the floor),
2. the engine (``evaluate``) on 1 thread, warm start and reduction included,
3. the engine on 1 thread in a child process pinned to one CPU (``sched_setaffinity``),
4. the engine on 2 threads,
5. the machine's own 2-process ceiling on the same model (two bare-step processes at
   once against one: what two independent workers get from this host right now),

and forms the ratios within the repeat: overhead = engine CPU / bare CPU (target
<= 1.15), speed-up = 1-thread wall / 2-thread wall (target >= 1.8), and the ceiling.
The medians over repeats are reported, with the hypervisor's steal share, and the
median speed-up over the repeats whose ceiling reached 1.9x: in an hour when this
host's two vCPUs do not get two cores' worth (ceilings of 1.4-1.6x happen here), no
program reaches 1.8x, so those repeats say more about the host than the engine.

Why a pinned 1-thread figure too: ``nthread=1`` runs the whole call in the caller's
thread (:mod:`snakemj.engine.executors`), so "1 thread" should take one core and no more. The
child pinned to one CPU checks it: pinned and unpinned walls agree.

Usage: ``python scripts/benchmark_ratios.py [--gaits 128] [--repeats 5] [--ground G] [--quick]
[--out DIR]``;
the results go to ``renders/benchmarks/benchmark_ratios.{md,json}`` by default.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

import _bench as bench
from snakemj.engine.evaluate import evaluate
from snakemj.engine.machine import MachineMeter
from snakemj.params import Robot

GROUNDS = ("viscous", "contact")
# A repeat in which two bare-step processes got at least this over one ran on a host that
# gave both cores; the speed-up over those repeats is reported beside the median of all.
QUIET_CEILING = 1.9

# Child process: pin to one CPU before anything starts a thread, warm up, time one call.
_ONE_CORE = """
import json, os, sys, time
os.sched_setaffinity(0, {int(sys.argv[3])})
import numpy as np
from snakemj.engine.evaluate import evaluate
gaits = np.load(sys.argv[1])
evaluate(gaits[:2], ground=sys.argv[2], nthread=1)
wall, cpu = time.perf_counter(), time.process_time()
evaluate(gaits, ground=sys.argv[2], nthread=1)
print(json.dumps([time.perf_counter() - wall, time.process_time() - cpu]))
"""


def one_core(gaits_file: str, ground: str) -> tuple[float, float]:
    """Wall and CPU s of ``evaluate(nthread=1)`` in a child pinned to this process's first CPU."""
    cpu = min(os.sched_getaffinity(0))
    out = subprocess.run([sys.executable, "-c", _ONE_CORE, gaits_file, ground, str(cpu)],
                         check=True, capture_output=True, text=True).stdout
    wall, cpu_s = json.loads(out.strip().splitlines()[-1])
    return wall, cpu_s


def measure(n_gaits: int, repeats: int, seed: int, log,
            grounds: tuple[str, ...] = GROUNDS) -> dict:
    sample = bench.grid_sample(n_gaits, seed)
    out = {}
    handle, gaits_file = tempfile.mkstemp(suffix=".npy")
    os.close(handle)
    np.save(gaits_file, sample)
    try:
        for ground in grounds:
            out[ground] = _measure_ground(sample, gaits_file, ground, repeats, log)
    finally:
        os.unlink(gaits_file)
    return out


def _measure_ground(sample: np.ndarray, gaits_file: str, ground: str, repeats: int,
                    log) -> dict:
    ev, plan = bench.recorded_evaluate(sample, ground=ground, nthread=1)  # warm-up + plan
    steps = plan.steps(ev)
    runs = []
    meter = MachineMeter()
    for r in range(repeats):
        bare = bench.bare_steps(ground, plan, steps, Robot()).sum(axis=0)  # (wall, CPU)
        clock = bench.Clock()
        evaluate(sample, ground=ground, nthread=1)
        one = clock.read()
        pinned = one_core(gaits_file, ground)
        clock = bench.Clock()
        evaluate(sample, ground=ground, nthread=2)
        two = clock.read()
        ceiling = bench.machine_ceiling(int(2.0 / max(bare[1] / steps.sum(), 1e-6)), repeats=1,
                                     ground=ground)["speedup"]
        runs.append({"bare_cpu_s": float(bare[1]), "one_cpu_s": one[1], "one_wall_s": one[0],
                     "one_core_wall_s": pinned[0], "one_core_cpu_s": pinned[1],
                     "two_wall_s": two[0], "overhead": one[1] / bare[1],
                     "speedup": one[0] / two[0], "core_speedup": pinned[0] / two[0],
                     "ceiling": ceiling})
        log(f"{ground} repeat {r + 1}: overhead {runs[-1]['overhead']:.3f}, 2-thread "
            f"{runs[-1]['speedup']:.2f}x (over one core {runs[-1]['core_speedup']:.2f}x), "
            f"ceiling {ceiling:.2f}x")
    med = {k: statistics.median(run[k] for run in runs) for k in runs[0]}
    return {"runs": runs, "median": med, "steps": int(steps.sum()),
            "steal_share": meter.read()["steal_share"]}


def markdown(result: dict, n_gaits: int, repeats: int) -> str:
    lines = [f"{n_gaits} grid gaits, {repeats} interleaved repeats; medians (min-max):", "",
             "| ground | steps | bare us/step | engine 1 thread us/step | overhead (<= 1.15) "
             "| 2-thread speed-up (>= 1.8) | 2 threads over one pinned core | machine ceiling "
             f"| speed-up / ceiling | speed-up where ceiling >= {QUIET_CEILING} (repeats) | steal |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for ground, r in result.items():
        m, runs = r["median"], r["runs"]

        def span(key: str, fmt: str) -> str:
            vals = [run[key] for run in runs]
            return f"{m[key]:{fmt}} ({min(vals):{fmt}}-{max(vals):{fmt}})"

        ratio = statistics.median(run["speedup"] / run["ceiling"] for run in runs)
        quiet = [run["speedup"] for run in runs if run["ceiling"] >= QUIET_CEILING]
        quiet_cell = f"{statistics.median(quiet):.2f} ({len(quiet)})" if quiet else "- (0)"
        steal = r["steal_share"]
        lines.append(
            f"| {ground} | {r['steps']} | {1e6 * m['bare_cpu_s'] / r['steps']:.1f} | "
            f"{1e6 * m['one_cpu_s'] / r['steps']:.1f} | {span('overhead', '.3f')} | "
            f"{span('speedup', '.2f')} | {span('core_speedup', '.2f')} | "
            f"{span('ceiling', '.2f')} | {ratio:.2f} | {quiet_cell} | "
            f"{'-' if steal is None else f'{100 * steal:.1f} %'} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--gaits", type=int, default=128, help="grid gaits per evaluate call")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--ground", choices=GROUNDS, help="one ground only (default: both)")
    bench.add_options(p, repeats=5)
    args = bench.parse(p, argv)
    if args.quick:
        args.gaits, args.ground = 2, args.ground or "viscous"
    t0 = time.perf_counter()
    result = measure(args.gaits, args.repeats, args.seed, bench.stamped_log(t0),
                     (args.ground,) if args.ground else GROUNDS)
    text = (markdown(result, args.gaits, args.repeats)
            + f"\n\n(wall time {time.perf_counter() - t0:.0f} s)")
    bench.write_outputs("benchmark_ratios", text, result, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
