"""The kinematic backend on the report's whole 9000-gait grid in one evaluate call.

The graphical method's grid (alpha 3-90 deg, beta 6-180 deg, omega 0.5-5 rad/s; 30 x 30 x
10 gaits) evaluated by ``evaluate(backend="kinematic")`` (perfect tracking, compiled kernels,
its batches on the default threads) in one call: wall and CPU time of this process, measured
rather than extrapolated from a sample, and the gaits whose status is ok. The first call
(model set-up) is made on one gait before timing. The grid takes seconds, so ``--quick``
times the whole grid too (and ``--repeats`` is taken for the shared options but the grid
runs once). ``scripts/benchmark.py`` puts the same line under its table.

Usage: ``python scripts/benchmark_grid.py [--quick] [--out DIR]``; the results go to
``renders/benchmarks/benchmark_grid.{md,json}`` unless ``--out`` names another folder.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

import _bench as bench
import _bench_methods as methods
from _bench import Clock
from snakemj.engine.evaluate import evaluate


def full_grid(grid: np.ndarray) -> dict:
    """The kinematic backend on ``grid`` in one call: gaits, wall and CPU s, gaits ok."""
    clock = Clock()
    ev = evaluate(grid, backend="kinematic")
    wall, cpu = clock.read()
    return {"kinematic": {"gaits": len(grid), "wall_s": wall, "cpu_s": cpu,
                          "ok": int((ev.status == "ok").sum())}}


def notes(result: dict) -> list[str]:
    """One line per backend timed on the whole grid."""
    return [f"{name} backend on the whole {g['gaits']}-gait grid in one call: "
            f"{g['wall_s']:.1f} s wall, {g['cpu_s']:.1f} CPU s ({g['ok']} gaits ok)."
            for name, g in result.get("full_grid_measured", {}).items()]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    bench.add_options(parser, repeats=1)
    args = bench.parse(parser, argv)
    t0 = time.perf_counter()
    load_start = os.getloadavg()
    grid = bench.report_grid()
    evaluate(grid[:1], backend="kinematic")  # the first call, before timing
    result = {"full_grid_measured": full_grid(grid)}
    result = {"machine": bench.machine(load_start), **result,
              "wall_s": time.perf_counter() - t0}
    text = "\n".join(methods.preamble(result) + notes(result))
    bench.write_outputs("benchmark_grid", text, result, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
