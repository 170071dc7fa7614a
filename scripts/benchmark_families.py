"""What a gait of a general family costs against a serpenoid gait on the same backend.

The target: a general gait costs at most 1.5x a serpenoid gait on the same backend and
ground. Two things are measured on one seeded scrambled Sobol sample of serpenoid gaits
over the search space (eq. 24), evaluated as one batch with ``nthread=1`` (CPU s of this
process per gait):

(a) **The general path's overhead**: the same serpenoid gaits given as ``fourier1``,
    ``harmonic`` and ``harmonic2`` parameters (``GaitFamily.from_serpenoid``: the same
    motions, simulated as Fourier waveforms of K = 1, 3 and 3 harmonics instead of the
    serpenoid's own row). A zero 2nd harmonic leaves the waveform half-wave symmetric, so
    the ``harmonic2`` embedding is measured over the serpenoid's half cycle.
(b) **Gaits that use the family**: the same gaits with a 3rd harmonic of 10 deg
    (``harmonic``), a taper of 0.5 (``taper``) and a 2nd harmonic of 10 deg
    (``harmonic2``, no half-wave symmetry: its measured unit is a whole cycle, and on the
    ``coulomb`` ground its orbit search maps whole cycles).

Each repeat times the serpenoid batch and the variants alternately (serpenoid, variant 1,
serpenoid, variant 2, ..., serpenoid); a variant's ratio in a repeat is its time over the
mean of the two serpenoid times around it, and the table gives the medians over repeats, so
that the host's drift cancels. A batch faster than ``--cheap`` seconds is called several
times in a row per timing (the same count on both sides). Each call fills a
:class:`~snakemj.engine.timings.Timings` (both sides alike), whose counts explain a ratio:
MuJoCo's gait-steps and the Coulomb orbit search's half cycles per gait.

Usage: ``python scripts/benchmark_families.py [--repeats 3] [--seed 0] [--quick] [--out DIR]``;
the results go to ``renders/benchmarks/families.{md,json}`` by default. ``--quick``: 2 gaits,
one repeat, the ``kinematic`` and ``mujoco`` backends on the viscous ground only.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import sys
import time

import numpy as np
from scipy.stats import qmc

import _bench as bench
import _bench_methods as methods
from _bench import Clock
from snakemj.engine.evaluate import evaluate
from snakemj.engine.evaluation import Evaluation
from snakemj.engine.setup import Setup
from snakemj.engine.timings import Timings
from snakemj.params import Robot, SearchSpace
from snakemj.physics.families import GaitFamily, family

TARGET = 1.5  # the most a general gait may cost, as a multiple of a serpenoid gait
ADDED_DEG = 10.0  # deg, the added harmonic of part (b)
TAPER = 0.5  # the taper of part (b)
# (backend, ground, gaits): fewer on the Coulomb grounds, whose gaits cost more.
CASES: tuple[tuple[str, str, int], ...] = (
    ("kinematic", "viscous", 64),
    ("mujoco", "viscous", 16),
    ("mujoco", "contact", 16),
    ("analytic", "viscous", 16),
    ("mujoco", "coulomb", 16),
    ("kinematic", "coulomb", 8),
)
QUICK_CASES: tuple[tuple[str, str, int], ...] = (("kinematic", "viscous", 2),
                                                 ("mujoco", "viscous", 2))


def sobol_gaits(count: int, seed: int, space: SearchSpace = SearchSpace()) -> np.ndarray:
    """(count, 3) serpenoid gaits of a scrambled Sobol sequence over ``space`` (rad, rad/s)."""
    unit = qmc.Sobol(3, scramble=True, seed=seed).random(count)
    return space.lower + unit * (space.upper - space.lower)


def with_param(fam: GaitFamily, gaits: np.ndarray, n_links: int, **values: float) -> np.ndarray:
    """``fam``'s parameters of the serpenoid ``gaits`` with the named parameters set."""
    params = fam.from_serpenoid(gaits, n_links)
    for name, value in values.items():
        params[:, fam.names.index(name)] = value
    return params


def variants(gaits: np.ndarray, n_links: int) -> list[dict]:
    """The family batches timed against the serpenoid ``gaits``: part (a), then part (b)."""
    s3, s2 = math.radians(ADDED_DEG), math.radians(ADDED_DEG)
    out = []
    for name in ("fourier1", "harmonic", "harmonic2"):
        fam = family(name, n_links=n_links)
        out.append({"part": "a", "family": name, "label": f"{name} (the serpenoid gaits)",
                    "fam": fam, "params": fam.from_serpenoid(gaits, n_links)})
    harmonic, taper = family("harmonic", n_links=n_links), family("taper", n_links=n_links)
    out.append({"part": "b", "family": "harmonic", "label": f"harmonic, s3 {ADDED_DEG:g} deg",
                "fam": harmonic, "params": with_param(harmonic, gaits, n_links, s3=s3)})
    out.append({"part": "b", "family": "taper", "label": f"taper {TAPER:g}",
                "fam": taper, "params": with_param(taper, gaits, n_links, taper=TAPER)})
    h2 = family("harmonic2", n_links=n_links)
    out.append({"part": "b", "family": "harmonic2",
                "label": f"harmonic2, s2 {ADDED_DEG:g} deg (whole cycle)",
                "fam": h2, "params": with_param(h2, gaits, n_links, s2=s2)})
    return out


def timed_batch(setup: Setup, params: np.ndarray, fam: GaitFamily | None,
                calls: int) -> tuple[np.ndarray, Evaluation, Timings]:
    """(wall, CPU) s per gait of ``calls`` evaluate calls on ``params`` (one thread)."""
    timings = Timings()
    clock = Clock()
    for _ in range(calls):
        ev = evaluate(params, setup=setup, family=fam, nthread=1, timings=timings)
    return np.array(clock.read()) / (calls * len(params)), ev, timings


def explain(ev: Evaluation, timings: Timings, calls: int) -> dict:
    """Per gait of one call: gaits ok, measured cycles, MuJoCo steps, orbit half cycles."""
    n = len(ev) * calls
    steps = timings.counts.get("rollout steps")
    halves = timings.counts.get("orbit half cycles")
    return {"ok": int((ev.status == "ok").sum()), "cycles_mean": float(np.nanmean(ev.cycles)),
            "steps_per_gait": None if steps is None else steps / n,
            "orbit_half_cycles_per_gait": None if halves is None else halves / n,
            "stage_cpu_s_per_gait": {k: s.cpu_s / n for k, s in timings.stages.items()
                                     if k in ("start", "run", "refine", "periodic orbit",
                                              "rollout", "reference")}}


def measure_case(backend: str, ground: str, n_gaits: int, *, repeats: int, seed: int,
                 cheap_s: float, log: bench.Log) -> list[dict]:
    """The serpenoid row and one row per variant of one backend and ground."""
    setup = Setup(backend=backend, ground=ground)
    n_links = setup.robot.n_links
    gaits = sobol_gaits(n_gaits, seed)
    vs = variants(gaits, n_links)
    # The first call (compiling the model) decides how many calls a timing makes.
    pilot, _, _ = timed_batch(setup, gaits, None, 1)
    calls = max(1, math.ceil(cheap_s / (pilot[1] * n_gaits)))
    serp_t, serp_x = [], None
    var_t: list[list[np.ndarray]] = [[] for _ in vs]
    ratios: list[list[float]] = [[] for _ in vs]
    for r in range(repeats):
        t, ev, tm = timed_batch(setup, gaits, None, calls)
        serp_t.append(t)
        serp_x = serp_x or explain(ev, tm, calls)
        for i, v in enumerate(vs):
            t, ev, tm = timed_batch(setup, v["params"], v["fam"], calls)
            var_t[i].append(t)
            v.setdefault("x", explain(ev, tm, calls))
            s, _, _ = timed_batch(setup, gaits, None, calls)
            serp_t.append(s)
            ratios[i].append(float(t[1] / (0.5 * (serp_t[-2][1] + serp_t[-1][1]))))
        log(f"{backend} {ground} repeat {r + 1}/{repeats}: "
            + ", ".join(f"{v['family']}{v['part']} {ratios[i][-1]:.2f}x"
                        for i, v in enumerate(vs)))
    base = {"backend": backend, "ground": ground, "gaits": n_gaits, "calls_per_timing": calls}
    rows = [{**base, "part": "-", "family": "serpenoid", "label": "serpenoid",
             "cpu_s_per_gait": statistics.median(t[1] for t in serp_t),
             "wall_s_per_gait": statistics.median(t[0] for t in serp_t),
             "cpu_s_per_gait_all": [t[1] for t in serp_t], "ratio": 1.0, "ratio_all": None,
             **serp_x}]
    for i, v in enumerate(vs):
        ratio = statistics.median(ratios[i])
        rows.append({**base, "part": v["part"], "family": v["family"], "label": v["label"],
                     "cpu_s_per_gait": statistics.median(t[1] for t in var_t[i]),
                     "wall_s_per_gait": statistics.median(t[0] for t in var_t[i]),
                     "cpu_s_per_gait_all": [t[1] for t in var_t[i]], "ratio": ratio,
                     "ratio_all": ratios[i], "within_target": ratio <= TARGET, **v["x"]})
    for row in rows:
        print(f"{backend} {ground} {row['label']}: {row['ok']}/{n_gaits} ok, "
              f"{row['cpu_s_per_gait']:.4g} CPU s/gait, {row['ratio']:.3f}x", file=sys.stderr,
              flush=True)
    return rows


def markdown(result: dict) -> str:
    rows = result["rows"]
    out = methods.preamble({"machine": result["machine"]}) + [
        f"Gait families against the serpenoid (target: at most {TARGET:g}x a serpenoid gait on "
        f"the same backend and ground). Scrambled Sobol serpenoid gaits over the search space "
        f"(seed {result['seed']}), one batch per call, nthread=1; CPU s per gait, median over "
        f"{result['repeats']} repeats; ratio: median over the repeats of the variant's time "
        "over the mean of the serpenoid timings just before and after it. Part a: the same "
        "serpenoid gaits as that family's parameters; part b: those gaits with "
        f"a 3rd harmonic of {ADDED_DEG:g} deg, a taper of {TAPER:g} or a 2nd harmonic of "
        f"{ADDED_DEG:g} deg (phases 0). Steps: MuJoCo's gait-steps per gait; half cycles: "
        "the Coulomb orbit search's, the measured one included.", "",
        "| backend | ground | part | family | gaits | ok | CPU s/gait | ratio to serpenoid | "
        f"within {TARGET:g}x | cycles | steps/gait | orbit half cycles |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        within = "-" if r["part"] == "-" else ("yes" if r["within_target"] else "no")
        out.append(f"| {r['backend']} | {r['ground']} | {r['part']} | {r['label']} | "
                   f"{r['gaits']} | {r['ok']}/{r['gaits']} | {r['cpu_s_per_gait']:.4g} | "
                   f"{r['ratio']:.3f} | {within} | {r['cycles_mean']:.3g} | "
                   f"{bench.fmt(r['steps_per_gait'], '.0f')} | "
                   f"{bench.fmt(r['orbit_half_cycles_per_gait'], '.2f')} |")
    over = [r for r in rows if r["part"] != "-" and not r["within_target"]]
    if over:
        summary = f"Above {TARGET:g}x: " + "; ".join(
            f"{r['backend']} {r['ground']} {r['label']} ({r['ratio']:.2f}x)" for r in over) + "."
    else:
        summary = f"Every variant is within {TARGET:g}x."
    out += ["", summary, "", f"(wall time {result['wall_s']:.0f} s)"]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seed", type=int, default=0, help="seed of the Sobol sample")
    parser.add_argument("--cheap", type=float, default=0.25, metavar="S",
                        help="a batch faster than S seconds is timed over several calls "
                             "(default: %(default)s)")
    bench.add_options(parser, repeats=3)
    args = bench.parse(parser, argv)
    t0 = time.perf_counter()
    load_start = os.getloadavg()
    log = bench.stamped_log(t0)
    cases = QUICK_CASES if args.quick else CASES
    cheap_s = 0.0 if args.quick else args.cheap
    rows = []
    for backend, ground, n in cases:
        rows += measure_case(backend, ground, n, repeats=args.repeats, seed=args.seed,
                             cheap_s=cheap_s, log=log)
    result = {"machine": bench.machine(load_start), "seed": args.seed,
              "repeats": args.repeats, "target": TARGET, "robot": str(Robot()),
              "rows": rows, "wall_s": time.perf_counter() - t0}
    bench.write_outputs("families", markdown(result), result, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
