"""The table of ways to score a gait that ``benchmark.py`` and its parts fill.

``scripts/benchmark.py`` measures every way side by side in one run; ``benchmark_tight.py``
(the tight references the errors are measured against), ``benchmark_mujoco.py`` (the MuJoCo
rows) and ``benchmark_analytic.py`` (the analytic model's rows) each measure one part of it on
their own. They share, from here, what is measured (:class:`Plan`: the full and ``--quick``
sizes), on which gaits (:class:`Gaits`: the single-gait probes and a seeded sample of the
report's grid), the warm-up before anything is timed, the rows with their errors against the
references (:class:`Rows`) and the table's Markdown.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
from typing import Any, Callable

import numpy as np

import _bench as bench
from snakemj.engine.evaluate import evaluate
from snakemj.engine.evaluation import Evaluation
from snakemj.params import TIGHT, Simulation

GROUNDS = ("viscous", "contact")
OMEGAS = (0.5, 2.0, 5.0)  # rad/s, single-gait probes
PROBE_DEG = (30.0, 60.0)  # alpha, beta of the probes, deg
GRID_POINTS = 9000
FAST_SPEED = 0.1  # m/s; relative speed errors are quoted only for gaits at least this fast


@dataclasses.dataclass(frozen=True)
class Plan:
    """How much to measure."""

    sample: int  # grid gaits timed as one batch
    error_probes: tuple[int, ...]  # probes (indices into OMEGAS) compared with TIGHT
    error_sample: int  # first sample gaits compared with MuJoCo at TIGHT
    analytic_error_sample: int  # first sample gaits compared with the analytic model at TIGHT
    ivp_sample: int  # first sample gaits also run through solve_ivp
    repeats: int  # repeats of a cheap single-gait run (median)
    cheap_s: float  # a run shorter than this is repeated, s
    analytic_tight: bool  # analytic model at TIGHT as reference (else MuJoCo viscous TIGHT)
    ceiling_steps: int = 60000  # bare steps per process in the 2-process ceiling


# The analytic model at TIGHT costs ~1 ms per RK4 step in numpy whatever the batch, and a
# batch runs as long as its slowest gait, so FULL compares it on fewer gaits than MuJoCo.
FULL = Plan(sample=512, error_probes=(0, 1, 2), error_sample=8, analytic_error_sample=4,
            ivp_sample=4, repeats=5, cheap_s=2.0, analytic_tight=True)
# QUICK (seconds): the reference only at omega 5 (omega 0.5 at TIGHT alone takes ~45 s).
QUICK = Plan(sample=4, error_probes=(2,), error_sample=0, analytic_error_sample=0,
             ivp_sample=0, repeats=1, cheap_s=0.0, analytic_tight=False, ceiling_steps=2000)


@dataclasses.dataclass(frozen=True)
class Gaits:
    """The gaits of a run: probes, the grid, its sample and the sets checked against TIGHT."""

    probes: np.ndarray  # (3, 3) alpha, beta at PROBE_DEG and each of OMEGAS
    grid: np.ndarray  # (9000, 3) the report's grid
    sample: np.ndarray  # (plan.sample, 3) seeded draw from the grid
    error_sets: dict[str, np.ndarray]  # 'mujoco' | 'analytic' -> gaits compared with TIGHT
    error_probes: list[int]  # indices into OMEGAS of the probes in the error sets

    @classmethod
    def draw(cls, plan: Plan, seed: int) -> "Gaits":
        probes = np.array([[math.radians(PROBE_DEG[0]), math.radians(PROBE_DEG[1]), w]
                           for w in OMEGAS])
        grid = bench.report_grid()
        sample = bench.grid_sample(plan.sample, seed)
        ep = list(plan.error_probes)
        # Error sets: the chosen probes, then the first gaits of the sample.
        sets = {"mujoco": np.concatenate([probes[ep], sample[:plan.error_sample]]),
                "analytic": np.concatenate([probes[ep], sample[:plan.analytic_error_sample]])}
        return cls(probes, grid, sample, sets, ep)


def warm_up(probes: np.ndarray) -> None:
    """Compile and calibrate every model before anything is timed."""
    cheap = Simulation(settle_time=0.0, max_cycles=1)
    for ground in GROUNDS:
        evaluate(probes[2:], backend="mujoco", ground=ground, sim=cheap, nthread=1)
    evaluate(probes[2:], backend="analytic", sim=cheap)
    evaluate(probes[2:], backend="kinematic")


def setup(doc: str, argv: list[str] | None) -> tuple[argparse.Namespace, Plan]:
    """The options of a part of the table (``--seed`` and the shared ones) and its plan."""
    parser = argparse.ArgumentParser(description=doc.split("\n")[0])
    parser.add_argument("--seed", type=int, default=0, help="seed of the grid sample")
    bench.add_options(parser, repeats=FULL.repeats)
    args = bench.parse(parser, argv)
    return args, dataclasses.replace(QUICK if args.quick else FULL, repeats=args.repeats)


def header(plan: Plan, seed: int, gaits: Gaits, load_start: tuple[float, float, float]) -> dict:
    """The first keys of a result: the host, the plan and the gaits."""
    return {
        "machine": bench.machine(load_start),
        "plan": dataclasses.asdict(plan), "seed": seed,
        "simulation": dataclasses.asdict(Simulation()), "tight": dataclasses.asdict(TIGHT),
        "probes_deg": bench.degrees(gaits.probes), "sample_deg": bench.degrees(gaits.sample),
    }


# --- timing and the rows ----------------------------------------------------------------

def probe_runs(fn: Callable[[int], Any], plan: Plan) -> tuple[np.ndarray, list]:
    """(3, 2) median wall and CPU s of fn(i) for each probe i, and the results."""
    times, outs = np.empty((len(OMEGAS), 2)), []
    for i in range(len(OMEGAS)):
        wall, cpu, out = bench.timed(lambda: fn(i), repeats=plan.repeats, cheap_s=plan.cheap_s)
        times[i] = wall, cpu
        outs.append(out)
    return times, outs


def _fast_rel(v: np.ndarray, ref: np.ndarray) -> float | None:
    """Max relative speed error over gaits faster than FAST_SPEED (None if there are none)."""
    fast = np.abs(ref) >= FAST_SPEED
    return float(np.nanmax(bench.rel_err(v[fast], ref[fast]))) if fast.any() else None


class Rows:
    """The result table: one row per method and ground, errors against the references."""

    def __init__(self, ref: dict[str, Evaluation], error_probes: list[int]) -> None:
        self.ref, self.ep, self.rows = ref, error_probes, []

    def add(self, method: str, ground: str, probe: np.ndarray, sample_s: np.ndarray | None,
            n_sample: int, values: tuple | None, ref_key: str,
            steps_sample: float | None = None, status: Evaluation | None = None) -> dict:
        """Add a row.

        Args:
            probe: (3, 2) wall, CPU s per probe gait. sample_s: (2,) wall, CPU s per gait.
            values: (probe power (3,), probe speed (3,), sample power, sample speed) or None.
            ref_key: the reference the values are compared with.
        """
        row = {
            "method": method, "ground": ground,
            "wall_s_probe": [float(x) for x in probe[:, 0]],
            "cpu_s_probe": [float(x) for x in probe[:, 1]],
            "wall_s_per_gait_sample": None if sample_s is None else float(sample_s[0]),
            "cpu_s_per_gait_sample": None if sample_s is None else float(sample_s[1]),
            "n_sample": n_sample,
            "full_grid_core_h":
                None if sample_s is None else float(sample_s[1]) * GRID_POINTS / 3600,
            "steps_per_gait_sample": steps_sample,
            "power_err_probe": [None] * len(OMEGAS), "speed_err_probe": [None] * len(OMEGAS),
            "power_err_max": None, "speed_err_max": None, "n_err": 0,
            "status": None if status is None else
            {str(k): int(c) for k, c in zip(*np.unique(status.status, return_counts=True))},
        }
        if values is not None:
            row.update(self._errors(values, self.ref[ref_key], row))
        self.rows.append(row)
        return row

    def _errors(self, values: tuple, r: Evaluation, row: dict) -> dict:
        ep = self.ep
        probe_p, probe_v, sample_p, sample_v = (np.asarray(x, float) for x in values)
        n_s = min(len(sample_p), len(r) - len(ep))
        p = np.concatenate([probe_p[ep], sample_p[:n_s]])
        v = np.concatenate([probe_v[ep], sample_v[:n_s]])
        pe = bench.rel_err(p, r.power[:len(p)])
        se = np.abs(v - r.speed[:len(v)])  # m/s: some gaits barely move, so not relative
        for j, i in enumerate(ep):
            row["power_err_probe"][i], row["speed_err_probe"][i] = float(pe[j]), float(se[j])
        return dict(power_err_max=float(np.nanmax(pe)), speed_err_max=float(np.nanmax(se)),
                    n_err=len(pe), power=p.tolist(), speed=v.tolist(),
                    speed_rel_err_max_fast=_fast_rel(v, r.speed[:len(v)]))


# --- Markdown ---------------------------------------------------------------------------

def preamble(result: dict) -> list[str]:
    """The host, the probes and sample, and what the errors are measured against.

    The errors' sentence names the MuJoCo rows' references where the result has MuJoCo
    rows, and the others' where it names their reference (``reference``).
    """
    m, plan = result["machine"], result.get("plan")
    la0, la1 = m["loadavg_start"][0], m["loadavg_end"][0]
    lines = [
        f"Machine: {m['cpus']} cores, {m['cpu']}; Python {m['python']}, MuJoCo {m['mujoco']}, "
        f"numpy {m['numpy']}, scipy {m['scipy']}. 1-min load average {la0:.1f} at start, "
        f"{la1:.1f} at end (above {m['cpus']} means other processes shared the cores: CPU "
        "times are much less affected than wall times and the 2-thread speed-up)."]
    if "rows" not in result:
        return lines + [""]
    against = []
    if any(r["ground"] != "-" for r in result["rows"]):
        against.append(f"{plan['error_sample']} for the MuJoCo rows (MuJoCo at TIGHT on the "
                       "same ground)")
    if "reference" in result:
        against.append(f"{plan['analytic_error_sample']} for the others "
                       f"({result['reference']}; solve_ivp: at most {plan['ivp_sample']})")
    return lines + [
        f"Probes: alpha {PROBE_DEG[0]:g} deg, beta {PROBE_DEG[1]:g} deg, omega "
        f"{', '.join(f'{w:g}' for w in OMEGAS)} rad/s, each a batch of one (CPU s, median of up "
        f"to {plan['repeats']} runs when a run takes < {plan['cheap_s']:g} s). "
        f"Sample: {plan['sample']} grid gaits (seed {result['seed']}) as one batch; "
        f"full grid = sample CPU s per gait x {GRID_POINTS} (extrapolated, core-hours).",
        "Errors: max relative error against TIGHT over the probes at omega "
        f"{', '.join(f'{OMEGAS[i]:g}' for i in plan['error_probes'])} rad/s plus the "
        f"first sample gaits: {', '.join(against)}; n in the last column.",
        "",
    ]


def main_table(rows: list[dict]) -> list[str]:
    """The rows as Markdown table lines."""
    fmt = bench.fmt
    lines = [
        "| method | ground | CPU s/gait w=0.5 | w=2 | w=5 | CPU s/gait sample | wall s/gait sample "
        "| full grid (core-h, est.) | steps/gait | CPU us/step | overhead vs bare "
        "| power rel err | speed err (m/s) | speed rel err (v > 0.1 m/s) | n |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        p = r["cpu_s_probe"]
        has_err = r["n_err"] > 0
        lines.append(
            f"| {r['method']} | {r['ground']} | {fmt(p[0])} | {fmt(p[1])} | {fmt(p[2])} "
            f"| {fmt(r['cpu_s_per_gait_sample'])} | {fmt(r['wall_s_per_gait_sample'])} "
            f"| {fmt(r['full_grid_core_h'])} "
            f"| {fmt(r['steps_per_gait_sample'], '.0f')} "
            f"| {fmt(r.get('cpu_us_per_step_sample'))} | {fmt(r.get('overhead_vs_bare'))} "
            f"| {fmt(r['power_err_max'] if has_err else None, '.1e')} "
            f"| {fmt(r['speed_err_max'] if has_err else None, '.1e')} "
            f"| {fmt(r.get('speed_rel_err_max_fast'), '.1e')} | {r['n_err']} |"
        )
    return lines


def status_notes(rows: list[dict]) -> list[str]:
    """A line for each row whose sample has gaits that are not ok."""
    return [f"{r['method']} {r['ground']} sample status: {r['status']}." for r in rows
            if r["status"] and any(k != "ok" for k in r["status"])]
