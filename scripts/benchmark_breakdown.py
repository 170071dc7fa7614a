"""Where the time of one evaluate call goes, stage by stage, on each backend.

One ``evaluate`` call per backend (MuJoCo on the viscous and contact grounds, the analytic
PD loop, the perfect-tracking model) on a seeded sample of the report's grid, on one thread,
its stages timed by the engine's own collector (:class:`snakemj.engine.timings.Timings`):
each stage's CPU time on the clock of the thread that ran it. With one thread the whole call
runs in the caller's thread, so the rollout stage is the C rollout itself, and the Python
reduction is the rest of the backend's run. ``scripts/benchmark.py`` puts the same table
under its own.

Usage: ``python scripts/benchmark_breakdown.py [--gaits N] [--seed S] [--quick] [--out DIR]``;
the results go to ``renders/benchmarks/benchmark_breakdown.{md,json}``.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from typing import Any

import numpy as np

import _bench as bench
from snakemj.engine.evaluate import evaluate
from snakemj.engine.timings import Timings

# The table's rows: its label and the engine's stage (None: derived here).
ROWS = (
    ("evaluate total", None),
    ("warm start (periodic orbit)", "start"),
    ("periodic orbit", "periodic orbit"),
    ("backend total", "run"),
    ("initial MuJoCo states", "initial state"),
    ("rollout (C, GIL released)", "rollout"),
    ("reference + ctrl arrays", "reference"),
    ("CycleMeter.add_sums", "meter sums"),
    ("CycleMeter.add_boundaries", "meter boundaries"),
    ("python reduction (rest of simulate)", None),
    ("rollout calls", None),
)


def breakdown(gaits: np.ndarray, **options: Any) -> dict[str, float]:
    """CPU seconds per stage of one evaluate call, under the labels of :data:`ROWS`.

    Raises:
        ValueError: for the MuJoCo backend on more than one thread (its rollout would not
            run in the caller's thread, and the reduction could not be told from it).
    """
    timings = Timings()
    t0 = time.process_time()
    evaluate(gaits, timings=timings, **options)
    out: dict[str, float] = {"evaluate total": time.process_time() - t0}
    for label, name in ROWS:
        if name in timings.stages:
            out[label] = timings.cpu(name)
    if options.get("backend", "mujoco") == "mujoco":
        if timings.stages["rollout"].threads != {threading.get_ident()}:
            raise ValueError("breakdown of the MuJoCo backend needs nthread=1 (one thread)")
        inner = sum(timings.cpu(k) for k in ("initial state", "reference", "meter sums",
                                             "meter boundaries", "rollout"))
        out["python reduction (rest of simulate)"] = timings.cpu("run") - inner
        out["rollout calls"] = timings.stages["rollout"].calls
    if options.get("backend") != "kinematic":
        out.pop("periodic orbit", None)  # inside the warm start
    return out


def all_backends(sample: np.ndarray) -> dict[str, dict[str, float]]:
    """The breakdown of each backend on ``sample`` (MuJoCo on both viscous grounds)."""
    stages = {f"mujoco {g}": breakdown(sample, backend="mujoco", ground=g, nthread=1)
              for g in ("viscous", "contact")}
    stages["analytic"] = breakdown(sample, backend="analytic", nthread=1)
    stages["kinematic"] = breakdown(sample, backend="kinematic", nthread=1)
    return stages


def table(stages: dict[str, dict[str, float]]) -> list[str]:
    """The breakdown as Markdown table lines: one row per stage, one column per backend."""
    labels = [label for label, _ in ROWS if any(label in v for v in stages.values())]
    lines = ["| stage | " + " | ".join(stages) + " |", "|---|" + "---|" * len(stages)]
    for label in labels:
        cells = []
        for v in stages.values():
            x = v.get(label)
            cells.append("-" if x is None else format(x, ".0f" if label == "rollout calls"
                                                      else ".3g"))
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return lines


def warm_up(sample: np.ndarray) -> None:
    """Compile and calibrate every model before anything is timed."""
    for ground in ("viscous", "contact"):
        evaluate(sample[:1], ground=ground, nthread=1)
    evaluate(sample[:1], backend="analytic", nthread=1)
    evaluate(sample[:1], backend="kinematic", nthread=1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--gaits", type=int, default=64, help="grid gaits in the sample")
    parser.add_argument("--seed", type=int, default=0, help="seed of the grid sample")
    bench.add_options(parser, repeats=1)
    args = bench.parse(parser, argv)
    sample = bench.grid_sample(2 if args.quick else args.gaits, args.seed)
    warm_up(sample)
    t0 = time.perf_counter()
    stages = all_backends(sample)
    text = "\n".join([f"One evaluate call on {len(sample)} grid gaits (seed {args.seed}), "
                      "nthread=1, CPU s:", ""] + table(stages)
                     + ["", f"(wall time {time.perf_counter() - t0:.0f} s)"])
    bench.write_outputs("benchmark_breakdown", text,
                        {"gaits": len(sample), "seed": args.seed, "breakdown_cpu_s": stages},
                        args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
