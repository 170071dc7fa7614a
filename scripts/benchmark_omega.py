"""Per-gait cost of the MuJoCo engine in batches of gaits at one frequency, one thread.

The speed target is per gait at omega = 2 rad/s on one core; a batch of gaits is
the normal case (the warm start's fixed cost, ~0.2 s for a batch of one, is shared out).
For each omega in 0.5, 2 and 5 rad/s this draws ``--gaits`` gaits of the report's grid
at that omega (seeded), evaluates them as one batch with ``nthread=1`` on each ground,
repeats, and reports the median CPU seconds per gait, the steps per gait and, on the
first ``--check`` gaits, the error against the tight reference (``snakemj.params.TIGHT``).

Usage: ``python scripts/benchmark_omega.py [--gaits 64] [--repeats 3] [--check 4] [--quick]
[--out DIR]``;
the results go to ``renders/benchmarks/benchmark_omega.{md,json}`` by default.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import numpy as np

import _bench as bench
from snakemj.engine.evaluate import evaluate
from snakemj.params import TIGHT, Robot
from snakemj.study.grid import GridSpec

OMEGAS = (0.5, 2.0, 5.0)


def measure(n_gaits: int, repeats: int, check: int, seed: int,
            omegas: tuple[float, ...] = OMEGAS) -> list[dict]:
    grid = GridSpec().gaits()
    rows = []
    evaluate(grid[:2], ground="viscous", nthread=1)  # compile and calibrate first
    evaluate(grid[:2], ground="contact", nthread=1)
    for ground in ("viscous", "contact"):
        for omega in omegas:
            pool = grid[np.isclose(grid[:, 2], omega)]
            gaits = pool[np.random.default_rng(seed).choice(len(pool), n_gaits, replace=False)]
            cpu = []
            for _ in range(repeats):
                t0 = time.process_time()
                ev = evaluate(gaits, ground=ground, nthread=1)
                cpu.append((time.process_time() - t0) / n_gaits)
            ref = evaluate(gaits[:check], ground=ground, sim=TIGHT, nthread=2)
            moving = np.abs(ref.speed) > 0.1
            p_err = np.abs(ev.power[:check] / ref.power - 1)
            v_err = np.abs(ev.speed[:check] / ref.speed - 1)[moving]
            rows.append({
                "ground": ground, "omega": omega, "n_gaits": n_gaits,
                "cpu_s_per_gait_median": statistics.median(cpu), "cpu_s_per_gait_all": cpu,
                "cycles_mean": float(np.mean(ev.cycles)),
                "status_ok": int((ev.status == "ok").sum()),
                "power_rel_err_max": float(p_err.max()) if check else None,
                "speed_rel_err_max": float(v_err.max()) if v_err.size else None,
                "n_checked": check,
            })
            print(f"{ground} omega {omega}: {rows[-1]['cpu_s_per_gait_median']:.4f} CPU s/gait",
                  file=sys.stderr, flush=True)
    return rows


def markdown(rows: list[dict], n_gaits: int, repeats: int) -> str:
    out = [f"MuJoCo engine, one thread, batches of {n_gaits} grid gaits at one omega; median CPU "
           f"s per gait over {repeats} repeats; errors against TIGHT on the first gaits "
           "(speed: those faster than 0.1 m/s).", "",
           "| ground | omega rad/s | CPU s/gait | cycles (mean) | ok | power rel err | "
           "speed rel err | checked |", "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        fmt = (lambda x: "-" if x is None else f"{x:.1e}")
        out.append(f"| {r['ground']} | {r['omega']:g} | {r['cpu_s_per_gait_median']:.4f} | "
                   f"{r['cycles_mean']:.2f} | {r['status_ok']}/{r['n_gaits']} | "
                   f"{fmt(r['power_rel_err_max'])} | {fmt(r['speed_rel_err_max'])} | "
                   f"{r['n_checked']} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--gaits", type=int, default=64, help="gaits per batch")
    p.add_argument("--check", type=int, default=4, help="gaits compared with TIGHT")
    p.add_argument("--seed", type=int, default=0)
    bench.add_options(p, repeats=3)
    args = bench.parse(p, argv)
    omegas = OMEGAS
    if args.quick:  # the fastest omega alone, its TIGHT reference on one gait
        args.gaits, args.check, omegas = 2, 1, OMEGAS[-1:]
    t0 = time.perf_counter()
    rows = measure(args.gaits, args.repeats, args.check, args.seed, omegas)
    text = (markdown(rows, args.gaits, args.repeats)
            + f"\n\n(wall time {time.perf_counter() - t0:.0f} s)")
    bench.write_outputs("benchmark_omega", text, {"rows": rows, "robot": str(Robot())}, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
