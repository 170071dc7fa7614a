"""The tight references: their cost, and MuJoCo's viscous ground against the analytic model.

Every error of ``scripts/benchmark.py`` is measured against the tight reference
(``snakemj.params.TIGHT``: 0.125 ms steps, 4 s of settling, whole cycles) of the same model.
Timed here on its error sets (:class:`_bench_methods.Gaits`), each reference one call of
``evaluate(..., sim=TIGHT)``, wall time:

* MuJoCo at TIGHT on each ground (2 threads), on the probes at alpha 30 deg, beta 60 deg and
  omega 0.5, 2 and 5 rad/s and the first 8 gaits of the seeded 512-gait grid sample;
* the analytic model at TIGHT (batched RK4 in numpy) on the probes and the first 4.

The two viscous references are compared on the analytic model's gaits (the exact viscous
MJCF agrees with the model to ~1e-7). ``--quick``: the probe at omega 5 only, MuJoCo only
(MuJoCo viscous at TIGHT stands in for the analytic model, and nothing is compared).

Usage: ``python scripts/benchmark_tight.py [--seed S] [--quick] [--out DIR]``; the results go
to ``renders/benchmarks/benchmark_tight.{md,json}`` unless ``--out`` names another folder.
"""

from __future__ import annotations

import os
import sys
import time
from typing import Any, Callable

import numpy as np

import _bench as bench
import _bench_methods as methods
from _bench import Clock
from _bench_methods import GROUNDS, Gaits, Plan
from snakemj.engine.evaluate import evaluate
from snakemj.engine.evaluation import Evaluation
from snakemj.params import TIGHT


def tight_references(gaits: Gaits, plan: Plan, log: Callable[[str], None],
                     grounds: tuple[str, ...] = GROUNDS, analytic: bool = True) -> dict:
    """The TIGHT references of the error sets, their cost and the cross-check between them.

    Args:
        grounds: the grounds whose MuJoCo reference is made.
        analytic: whether the analytic rows' reference is made too (the analytic model at
            TIGHT, or under ``--quick`` MuJoCo viscous at TIGHT, which ``grounds`` must
            then include).

    Returns:
        ``ref`` (key -> Evaluation: each ground, and 'analytic'), ``seconds`` (key -> wall
        s), ``note`` (what the analytic rows are compared with, None without them) and
        ``cross`` (MuJoCo viscous against the analytic model at TIGHT, or None where one
        of them is missing or under ``--quick``).
    """
    ref: dict[str, Evaluation] = {}
    seconds: dict[str, float] = {}

    def reference(key: str, G: np.ndarray, **options: Any) -> None:
        log(f"  {key} at TIGHT on {len(G)} gaits")
        clock = Clock()
        ref[key] = evaluate(G, sim=TIGHT, **options)
        seconds[key] = clock.read()[0]
        log(f"  ... {seconds[key]:.1f} s wall")

    sets = gaits.error_sets
    for ground in grounds:
        reference(ground, sets["mujoco"], backend="mujoco", ground=ground, nthread=2)
    if not analytic:
        return {"ref": ref, "seconds": seconds, "cross": None, "note": None}
    k = len(sets["analytic"])
    if not plan.analytic_tight:
        ref["analytic"] = ref["viscous"].take(np.arange(k))
        return {"ref": ref, "seconds": seconds, "cross": None, "note":
                "MuJoCo viscous at TIGHT (stand-in for the analytic model at TIGHT, --quick)"}
    reference("analytic", sets["analytic"], backend="analytic")
    cross = None
    if "viscous" in ref:
        v = ref["viscous"].take(np.arange(k))
        cross = {"power": float(np.nanmax(bench.rel_err(v.power, ref["analytic"].power))),
                 "speed": float(np.nanmax(bench.rel_err(v.speed, ref["analytic"].speed))),
                 "gaits": k}
    return {"ref": ref, "seconds": seconds, "cross": cross, "note": "analytic model at TIGHT"}


def as_json(refs: dict) -> dict:
    """The references' part of a result: what they are, their cost, values and cross-check."""
    out = {} if refs["note"] is None else {"reference": refs["note"]}
    return {**out, "reference_wall_s": refs["seconds"],
            "references": {k: {"gaits_deg": bench.degrees(v.gaits), "power": v.power.tolist(),
                               "speed": v.speed.tolist(), "cycles": v.cycles.tolist(),
                               "status": v.status.tolist()} for k, v in refs["ref"].items()},
            "tight_cross_check": refs["cross"]}


def notes(result: dict) -> list[str]:
    """The cross-check (where there is one) and the references' wall time."""
    lines = []
    if result["tight_cross_check"]:
        c = result["tight_cross_check"]
        lines.append(f"Tight references: MuJoCo viscous vs analytic at TIGHT differ by at most "
                     f"{c['power']:.1e} (power), {c['speed']:.1e} (speed) on {c['gaits']} gaits.")
    lines.append("Tight reference cost (wall): " + ", ".join(
        f"{k} {v:.0f} s" for k, v in result["reference_wall_s"].items()))
    return lines


def main(argv: list[str] | None = None) -> int:
    args, plan = methods.setup(__doc__, argv)
    t0 = time.perf_counter()
    log = bench.stamped_log(t0)
    gaits = Gaits.draw(plan, args.seed)
    load_start = os.getloadavg()
    log("warm-up (compile and calibrate each model)")
    methods.warm_up(gaits.probes)
    log("tight references")
    refs = tight_references(gaits, plan, log)
    result = {**methods.header(plan, args.seed, gaits, load_start), **as_json(refs)}
    result["wall_s"] = time.perf_counter() - t0
    sets = {k: len(v) for k, v in gaits.error_sets.items()}
    text = "\n".join(methods.preamble(result) + [
        f"References on the error sets: {sets['mujoco']} gaits for MuJoCo on each ground, "
        f"{sets['analytic']} for the analytic rows ({refs['note']}).", ""] + notes(result))
    bench.write_outputs("benchmark_tight", text + f"\n\n(benchmark wall time "
                        f"{result['wall_s']:.0f} s)", result, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
