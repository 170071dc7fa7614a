"""Cost and accuracy of every way snakemj can score a gait, measured side by side in one run.

Rows (per gait, n = 6 snake, default Robot and Controller):

* ``bare mj_step``: ``mujoco.mj_step(nstep=N)`` on the engine's compiled model with the
  engine's time step and step count N (constant ctrl; the cost floor of MuJoCo).
* ``python loop``: mj_step with the reference slope set in ``ctrl`` and the sensors
  read in Python at every step (one gait at a time; power by the plain rectangle rule).
* ``engine 1 thread`` / ``engine 2 threads``: ``evaluate(backend="mujoco", nthread=1|2)``.
* ``solve_ivp``: the analytic eq. 4 closed loop by :func:`snakemj.integrate.simulate_ivp`
  (scipy DOP853, rtol 1e-6, atol 1e-9; warm start, settle, one measured cycle).
* ``analytic``: ``evaluate(backend="analytic")`` (batched fixed-step RK4 in numpy).
* ``kinematic``: ``evaluate(backend="kinematic")`` (perfect tracking).

Cost is wall time per gait for single gaits at alpha 30 deg, beta 60 deg and omega
0.5, 2 and 5 rad/s (each a batch of one; median over repeats where a run is cheap),
and over a seeded random sample of the report's 9000-point grid evaluated as one
batch; the full-grid figure is that per-gait cost times 9000 (an extrapolation).
Errors are relative to the tight reference (``snakemj.params.TIGHT``) of the same
model: MuJoCo at TIGHT on the same ground for the MuJoCo rows, the analytic model
at TIGHT for the others (``--quick`` uses MuJoCo viscous at TIGHT for those; the
exact viscous MJCF agrees with it to ~1e-7). Every first call (model compilation
and calibration) is made before timing.

Usage: ``python scripts/benchmark.py [--quick] [--json [PATH]] [--seed S]``.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import dataclasses
import inspect
import json
import math
import os
import platform
import statistics
import sys
import time
from typing import Any, Callable, Iterator

import mujoco
import numpy as np
import scipy

from snakemj import integrate, measure, mujoco_backend
from snakemj.evaluate import Evaluation, evaluate
from snakemj.gait import joint_reference
from snakemj.params import TIGHT, Controller, Robot, Simulation

GROUNDS = ("viscous", "contact")
OMEGAS = (0.5, 2.0, 5.0)  # rad/s, single-gait probes
PROBE_DEG = (30.0, 60.0)  # alpha, beta of the probes, deg
GRID_POINTS = 9000
IVP_RTOL, IVP_ATOL = 1e-6, 1e-9
CHUNK_STEPS = inspect.signature(mujoco_backend.simulate).parameters["chunk_steps"].default


@dataclasses.dataclass(frozen=True)
class Plan:
    """How much to measure."""

    sample: int  # grid gaits timed as one batch
    error_sample: int  # of those, also compared with the tight reference
    ivp_sample: int  # of those, also run through solve_ivp
    repeats: int  # repeats of a cheap single-gait run (median)
    cheap_s: float  # a run shorter than this is repeated, s
    analytic_tight: bool  # analytic model at TIGHT as reference (else MuJoCo viscous TIGHT)


FULL = Plan(sample=64, error_sample=8, ivp_sample=4, repeats=5, cheap_s=2.0, analytic_tight=True)
QUICK = Plan(sample=8, error_sample=0, ivp_sample=0, repeats=3, cheap_s=0.5, analytic_tight=False)


def report_grid() -> np.ndarray:
    """The 30 x 30 x 10 grid of the graphical method, (9000, 3) in rad, rad, rad/s."""
    a = np.radians(np.arange(3.0, 90.0 + 1e-9, 3.0))
    b = np.radians(np.arange(6.0, 180.0 + 1e-9, 6.0))
    w = np.arange(0.5, 5.0 + 1e-9, 0.5)
    return np.stack(np.meshgrid(a, b, w, indexing="ij"), axis=-1).reshape(-1, 3)


def timed(fn: Callable[[], Any], plan: Plan) -> tuple[float, Any]:
    """Median wall time of fn() over repeats (one run when it is not cheap), and its result."""
    t0 = time.perf_counter()
    out = fn()
    times = [time.perf_counter() - t0]
    while times[0] < plan.cheap_s and len(times) < plan.repeats:
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def engine_steps(ev: Evaluation, sim: Simulation) -> np.ndarray:
    """(B,) MuJoCo steps the engine took: whole rollout chunks up to the last measured boundary."""
    _, half, settle = mujoco_backend.step_plan(ev.gaits, sim)
    halves = np.where(np.isfinite(ev.cycles), 2 * ev.cycles, 2 * sim.max_cycles).astype(np.int64)
    need = settle + halves * half + 1
    return -(-need // CHUNK_STEPS) * CHUNK_STEPS


def _start(ground: str, gaits: np.ndarray, sim: Simulation, robot: Robot):
    base = mujoco_backend.compiled_model(robot, ground, Controller(), sim.integrator)
    y0 = integrate.warm_start(gaits, robot)
    states = mujoco_backend.initial_mujoco_state(base, y0, gaits, robot)
    dt, half, settle = mujoco_backend.step_plan(gaits, sim)
    return base, states, dt, half, settle


def bare_steps(ground: str, gaits: np.ndarray, steps: np.ndarray, sim: Simulation,
               robot: Robot) -> np.ndarray:
    """(B,) seconds of mj_step(nstep=steps[b]) from each gait's start state, ctrl held at 0."""
    base, states, dt, _, _ = _start(ground, gaits, sim, robot)
    data = mujoco.MjData(base)
    out = np.empty(len(gaits))
    for b in range(len(gaits)):
        model = copy.copy(base)
        model.opt.timestep = dt[b]
        mujoco.mj_setState(model, data, states[b], mujoco_backend.STATE_SPEC)
        data.ctrl[:] = 0.0
        t0 = time.perf_counter()
        mujoco.mj_step(model, data, nstep=int(steps[b]))
        out[b] = time.perf_counter() - t0
    return out


def python_loop(ground: str, gait: np.ndarray, steps: int, measured_end: int, sim: Simulation,
                robot: Robot) -> tuple[float, float, float]:
    """One gait stepped from Python: set ctrl, mj_step, read sensors, every step.

    Returns:
        seconds, mean power over the whole cycle ending at step ``measured_end`` (W),
        and |CoM displacement| / T over it (m/s).
    """
    g = gait[None, :]
    n = robot.n_links
    base, states, dt_, half_, _ = _start(ground, g, sim, robot)
    dt, half = float(dt_[0]), int(half_[0])
    model = copy.copy(base)
    model.opt.timestep = dt
    data = mujoco.MjData(model)
    mujoco.mj_setState(model, data, states[0], mujoco_backend.STATE_SPEC)
    lay = mujoco_backend.Layout(model, n)
    k_start = measured_end - 2 * half
    power, com0, com1 = 0.0, None, None
    t0 = time.perf_counter()
    for k in range(steps):
        phi_r, phi_r_dot, _ = joint_reference(g, np.array([[k * dt, (k + 1) * dt]]), n)
        data.ctrl[lay.kp_ctrl] = (phi_r[0, 1] - phi_r[0, 0]) / dt
        data.ctrl[lay.kd_ctrl] = (phi_r_dot[0, 1] - phi_r_dot[0, 0]) / dt
        mujoco.mj_step(model, data)
        s = data.sensordata  # consistent with the start of the step (time k dt)
        if k_start <= k < measured_end:
            power += float((s[lay.kp_torque] + s[lay.kd_torque]) @ s[lay.phi_dot])
        if k == k_start:
            com0 = s[lay.com].copy()
        if k == measured_end:
            com1 = s[lay.com].copy()
    seconds = time.perf_counter() - t0
    speed = float(np.hypot(*(com1 - com0))) / (2 * half * dt) if com1 is not None else math.nan
    return seconds, power / (2 * half), speed


def run_ivp(gaits: np.ndarray, robot: Robot, sim: Simulation) -> tuple[np.ndarray, np.ndarray,
                                                                         np.ndarray]:
    """(B,) seconds (warm start included), power W and speed m/s from simulate_ivp."""
    sec, power, speed = (np.empty(len(gaits)) for _ in range(3))
    for b, g in enumerate(gaits):
        t0 = time.perf_counter()
        y0 = integrate.warm_start(g[None, :], robot)[0]
        out = integrate.simulate_ivp(g, y0, robot, controller=Controller(),
                                     t_measure=sim.settle_time, cycles=1,
                                     rtol=IVP_RTOL, atol=IVP_ATOL)
        sec[b] = time.perf_counter() - t0
        power[b], speed[b] = out["power"], out["speed"]
    return sec, power, speed


# --- where time goes inside evaluate ------------------------------------------------

class Stopwatch:
    """Accumulated wall time of wrapped functions, s."""

    def __init__(self) -> None:
        self.totals: dict[str, float] = {}
        self.calls: dict[str, int] = {}

    def wrap(self, name: str, fn: Callable) -> Callable:
        def timed_fn(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                self.totals[name] = self.totals.get(name, 0.0) + time.perf_counter() - t0
                self.calls[name] = self.calls.get(name, 0) + 1
        return timed_fn


class _TimedPool:
    def __init__(self, pool, sw: Stopwatch) -> None:
        self._pool, self.rollout = pool, sw.wrap("rollout (C, GIL released)", pool.rollout)


@contextlib.contextmanager
def instrumented(sw: Stopwatch) -> Iterator[None]:
    """Time the stages of evaluate by wrapping module attributes (restored on exit)."""
    real_pool = mujoco_backend._pool
    patches = [
        (integrate, "warm_start", sw.wrap("warm start (periodic orbit)", integrate.warm_start)),
        (integrate, "periodic_orbit", sw.wrap("periodic orbit", integrate.periodic_orbit)),
        (integrate, "simulate_kinematic", sw.wrap("backend total", integrate.simulate_kinematic)),
        (integrate, "simulate_closed_loop",
         sw.wrap("backend total", integrate.simulate_closed_loop)),
        (mujoco_backend, "simulate", sw.wrap("backend total", mujoco_backend.simulate)),
        (mujoco_backend, "initial_mujoco_state",
         sw.wrap("initial MuJoCo states", mujoco_backend.initial_mujoco_state)),
        (mujoco_backend, "joint_reference",
         sw.wrap("reference + ctrl arrays", mujoco_backend.joint_reference)),
        (mujoco_backend, "_pool", lambda nthread: _TimedPool(real_pool(nthread), sw)),
        (measure.CycleMeter, "add", sw.wrap("CycleMeter.add", measure.CycleMeter.add)),
    ]
    saved = [(obj, name, getattr(obj, name)) for obj, name, _ in patches]
    try:
        for obj, name, new in patches:
            setattr(obj, name, new)
        yield
    finally:
        for obj, name, old in saved:
            setattr(obj, name, old)


def breakdown(gaits: np.ndarray, **options: Any) -> dict[str, float]:
    """Seconds per stage of one evaluate call; 'python reduction' is the rest of the backend."""
    sw = Stopwatch()
    with instrumented(sw):
        t0 = time.perf_counter()
        evaluate(gaits, **options)
        total = time.perf_counter() - t0
    out = {"evaluate total": total, **sw.totals}
    if options.get("backend") == "mujoco":
        inner = sum(sw.totals.get(k, 0.0) for k in (
            "rollout (C, GIL released)", "initial MuJoCo states", "reference + ctrl arrays",
            "CycleMeter.add"))
        out["python reduction (rest of simulate)"] = sw.totals["backend total"] - inner
        out["rollout calls"] = sw.calls.get("rollout (C, GIL released)", 0)
    if options.get("backend") != "kinematic":
        out.pop("periodic orbit", None)  # nested inside the warm start
    return out


# --- the measurement ----------------------------------------------------------------

def rel_err(x: np.ndarray, ref: np.ndarray) -> np.ndarray:
    return np.abs(np.asarray(x, float) - ref) / np.abs(ref)


def measure_all(plan: Plan, seed: int, log: Callable[[str], None]) -> dict:
    robot, sim = Robot(), Simulation()
    probes = np.array([[math.radians(PROBE_DEG[0]), math.radians(PROBE_DEG[1]), w]
                       for w in OMEGAS])
    grid = report_grid()
    sample = grid[np.random.default_rng(seed).choice(len(grid), plan.sample, replace=False)]
    err_set = np.concatenate([probes, sample[:plan.error_sample]])

    log("warm-up (compile and calibrate each model)")
    for ground in GROUNDS:
        evaluate(probes[2:], backend="mujoco", ground=ground, nthread=1)
    evaluate(probes[2:], backend="analytic")
    evaluate(probes[2:], backend="kinematic")

    log(f"tight references on {len(err_set)} gaits")
    ref: dict[str, Evaluation] = {}
    ref_seconds: dict[str, float] = {}
    for ground in GROUNDS:
        t0 = time.perf_counter()
        ref[ground] = evaluate(err_set, backend="mujoco", ground=ground, sim=TIGHT, nthread=2)
        ref_seconds[f"mujoco {ground}"] = time.perf_counter() - t0
        log(f"  mujoco {ground} TIGHT: {ref_seconds[f'mujoco {ground}']:.1f} s")
    if plan.analytic_tight:
        t0 = time.perf_counter()
        ref["analytic"] = evaluate(err_set, backend="analytic", sim=TIGHT)
        ref_seconds["analytic"] = time.perf_counter() - t0
        log(f"  analytic TIGHT: {ref_seconds['analytic']:.1f} s")
        ref_note = "analytic model at TIGHT"
    else:
        ref["analytic"] = ref["viscous"]
        ref_note = "MuJoCo viscous at TIGHT (stand-in for the analytic model at TIGHT, --quick)"
    references = {k: {"power": v.power.tolist(), "speed": v.speed.tolist(),
                      "status": v.status.tolist()} for k, v in ref.items()}
    cross = None
    if plan.analytic_tight:
        cross = {"power": float(np.nanmax(rel_err(ref["viscous"].power, ref["analytic"].power))),
                 "speed": float(np.nanmax(rel_err(ref["viscous"].speed, ref["analytic"].speed)))}

    rows: list[dict] = []

    def add_row(method: str, ground: str, probe_s, sample_s, n_sample, power, speed,
                ref_key: str, steps_probe=None, steps_sample=None, status=None) -> dict:
        r = ref[ref_key]
        n = len(power)
        pe = rel_err(power, r.power[:n]) if n else np.full(len(OMEGAS), np.nan)
        se = rel_err(speed, r.speed[:n]) if n else np.full(len(OMEGAS), np.nan)
        row = {
            "method": method, "ground": ground,
            "s_per_gait_probe": [float(x) for x in probe_s],
            "s_per_gait_sample": None if sample_s is None else float(sample_s),
            "n_sample": n_sample,
            "full_grid_h": None if sample_s is None else float(sample_s) * GRID_POINTS / 3600,
            "steps_per_gait_sample": steps_sample,
            "steps_probe": steps_probe,
            "power_err_probe": pe[:len(OMEGAS)].tolist(), "speed_err_probe": se[:len(OMEGAS)].tolist(),
            "power_err_max": float(np.nanmax(pe)) if n else None,
            "speed_err_max": float(np.nanmax(se)) if n else None,
            "n_err": int(n),
            "status": None if status is None else list(status),
        }
        rows.append(row)
        return row

    speedup: dict[str, dict] = {}
    steps_info: dict[str, dict] = {}
    for ground in GROUNDS:
        log(f"mujoco {ground}: engine")
        eng = {}
        for nthread in (1, 2):
            probe_t, probe_ev = [], []
            for i in range(len(OMEGAS)):
                t, ev = timed(lambda: evaluate(probes[i:i + 1], backend="mujoco", ground=ground,
                                               nthread=nthread), plan)
                probe_t.append(t)
                probe_ev.append(ev)
            t0 = time.perf_counter()
            sev = evaluate(sample, backend="mujoco", ground=ground, nthread=nthread)
            sample_t = time.perf_counter() - t0
            eng[nthread] = (probe_t, Evaluation.concatenate(probe_ev), sample_t, sev)
        probe_ev, sev = eng[1][1], eng[1][3]
        steps_probe = engine_steps(probe_ev, sim)
        steps_sample = engine_steps(sev, sim)
        power = np.concatenate([probe_ev.power, sev.power[:plan.error_sample]])
        speed = np.concatenate([probe_ev.speed, sev.speed[:plan.error_sample]])
        status = np.unique(sev.status, return_counts=True)
        for nthread in (1, 2):
            probe_t, _, sample_t, _ = eng[nthread]
            add_row(f"engine {nthread} thread{'s' if nthread > 1 else ''}", ground, probe_t,
                    sample_t / len(sample), len(sample), power, speed, ground,
                    steps_probe.tolist(), float(steps_sample.mean()),
                    status=[f"{s}: {c}" for s, c in zip(*status)])
        speedup[ground] = {"sample": eng[1][2] / eng[2][2],
                           "probes": [a / b for a, b in zip(eng[1][0], eng[2][0])]}

        log(f"mujoco {ground}: bare mj_step and python loop")
        bare_probe = [timed(lambda: bare_steps(ground, probes[i:i + 1], steps_probe[i:i + 1],
                                               sim, robot)[0], plan)[0] for i in range(len(OMEGAS))]
        bare_sample = bare_steps(ground, sample, steps_sample, sim, robot)
        bare_us = 1e6 * bare_sample.sum() / steps_sample.sum()
        add_row("bare mj_step (floor)", ground, bare_probe, bare_sample.mean(), len(sample),
                np.full(0, np.nan), np.full(0, np.nan), ground, steps_probe.tolist(),
                float(steps_sample.mean()))
        _, half, settle = mujoco_backend.step_plan(probes, sim)
        loop_t, loop_p, loop_v = [], [], []
        for i in range(len(OMEGAS)):
            end = int(settle[i] + round(2 * probe_ev.cycles[i]) * half[i])
            t, (sec, p, v) = timed(lambda: python_loop(ground, probes[i], int(steps_probe[i]), end,
                                                       sim, robot), plan)
            loop_t.append(sec)
            loop_p.append(p)
            loop_v.append(v)
        loop_us = 1e6 * np.array(loop_t) / steps_probe
        # The loop runs single gaits only; its sample figure is its cost per step times the
        # engine's steps on the sample.
        add_row("python loop (est. on sample)", ground, loop_t,
                float(np.median(loop_us)) * 1e-6 * steps_sample.mean(), len(sample),
                np.array(loop_p), np.array(loop_v), ground, steps_probe.tolist(),
                float(steps_sample.mean()))
        steps_info[ground] = {"bare_us_per_step": bare_us, "python_loop_us_per_step": loop_us.tolist()}
        for r in rows:
            if r["ground"] != ground:
                continue
            per_step = r["s_per_gait_sample"] * 1e6 / r["steps_per_gait_sample"]
            r["us_per_step_sample"] = per_step
            r["overhead_vs_bare"] = per_step / bare_us

    log("analytic: solve_ivp")
    ivp_set = np.concatenate([probes, sample[:plan.ivp_sample]])
    ivp_t, ivp_p, ivp_v = run_ivp(ivp_set, robot, sim)
    n_err = len(OMEGAS) + min(plan.ivp_sample, plan.error_sample)
    add_row("solve_ivp DOP853 rtol 1e-6", "-", ivp_t[:len(OMEGAS)],
            ivp_t[len(OMEGAS):].mean() if plan.ivp_sample else None, plan.ivp_sample,
            ivp_p[:n_err], ivp_v[:n_err], "analytic")

    for backend in ("analytic", "kinematic"):
        log(f"{backend} backend")
        probe_t, probe_ev = [], []
        for i in range(len(OMEGAS)):
            t, ev = timed(lambda: evaluate(probes[i:i + 1], backend=backend), plan)
            probe_t.append(t)
            probe_ev.append(ev)
        probe_ev = Evaluation.concatenate(probe_ev)
        t0 = time.perf_counter()
        sev = evaluate(sample, backend=backend)
        sample_t = time.perf_counter() - t0
        status = np.unique(sev.status, return_counts=True)
        add_row(f"{backend} backend", "-", probe_t, sample_t / len(sample), len(sample),
                np.concatenate([probe_ev.power, sev.power[:plan.error_sample]]),
                np.concatenate([probe_ev.speed, sev.speed[:plan.error_sample]]), "analytic",
                status=[f"{s}: {c}" for s, c in zip(*status)])

    log("breakdown of evaluate on the sample")
    stages = {f"mujoco {g}": breakdown(sample, backend="mujoco", ground=g, nthread=1)
              for g in GROUNDS}
    stages["analytic"] = breakdown(sample, backend="analytic")
    stages["kinematic"] = breakdown(sample, backend="kinematic")

    return {
        "machine": {
            "cpus": os.cpu_count(), "cpu": _cpu_name(), "python": platform.python_version(),
            "mujoco": mujoco.__version__, "numpy": np.__version__, "scipy": scipy.__version__,
        },
        "plan": dataclasses.asdict(plan), "seed": seed,
        "probes_deg": [[PROBE_DEG[0], PROBE_DEG[1], w] for w in OMEGAS],
        "sample_deg": np.column_stack([np.degrees(sample[:, :2]), sample[:, 2]]).round(6).tolist(),
        "reference": ref_note, "reference_seconds": ref_seconds, "references": references,
        "tight_cross_check": cross,
        "rows": rows, "thread_speedup": speedup, "steps": steps_info, "breakdown_s": stages,
    }


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


# --- output -------------------------------------------------------------------------------

def _fmt(x: float | None, spec: str = ".3g") -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def markdown(result: dict) -> str:
    m = result["machine"]
    lines = [
        f"Machine: {m['cpus']} cores, {m['cpu']}; Python {m['python']}, MuJoCo {m['mujoco']}, "
        f"numpy {m['numpy']}, scipy {m['scipy']}.",
        f"Probes: alpha {PROBE_DEG[0]:g} deg, beta {PROBE_DEG[1]:g} deg, omega "
        f"{', '.join(f'{w:g}' for w in OMEGAS)} rad/s, each a batch of one. Sample: "
        f"{result['plan']['sample']} grid gaits (seed {result['seed']}) as one batch; "
        f"full grid = sample cost per gait x {GRID_POINTS} (extrapolated).",
        f"Errors: max relative error over {len(OMEGAS)} probes + {result['plan']['error_sample']} "
        f"sample gaits against TIGHT (MuJoCo rows: MuJoCo at TIGHT on the same ground; "
        f"others: {result['reference']}).",
        "",
        "| method | ground | s/gait w=0.5 | w=2 | w=5 | s/gait sample | full grid (h, est.) "
        "| steps/gait | us/step | overhead vs bare | power err | speed err |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["rows"]:
        p = r["s_per_gait_probe"]
        has_err = r["n_err"] > 0
        lines.append(
            f"| {r['method']} | {r['ground']} | {_fmt(p[0])} | {_fmt(p[1])} | {_fmt(p[2])} "
            f"| {_fmt(r['s_per_gait_sample'])} | {_fmt(r['full_grid_h'])} "
            f"| {_fmt(r['steps_per_gait_sample'], '.0f')} | {_fmt(r.get('us_per_step_sample'))} "
            f"| {_fmt(r.get('overhead_vs_bare'))} "
            f"| {_fmt(r['power_err_max'] if has_err else None, '.1e')} "
            f"| {_fmt(r['speed_err_max'] if has_err else None, '.1e')} |"
        )
    lines.append("")
    for g, s in result["thread_speedup"].items():
        lines.append(f"2-thread speed-up, mujoco {g}: {s['sample']:.2f}x on the sample "
                     f"(single-gait probes: {', '.join(f'{x:.2f}' for x in s['probes'])}).")
    for g, s in result["steps"].items():
        lines.append(f"mujoco {g}: bare mj_step {s['bare_us_per_step']:.1f} us/step; python loop "
                     f"{', '.join(f'{x:.1f}' for x in s['python_loop_us_per_step'])} us/step.")
    if result["tight_cross_check"]:
        c = result["tight_cross_check"]
        lines.append(f"Tight references: MuJoCo viscous vs analytic at TIGHT differ by at most "
                     f"{c['power']:.1e} (power), {c['speed']:.1e} (speed).")
    lines.append("Tight reference cost: " + ", ".join(
        f"{k} {v:.0f} s" for k, v in result["reference_seconds"].items()))
    lines += ["", "Where the time goes (one evaluate call on the sample, nthread=1, s):", ""]
    stages = result["breakdown_s"]
    names = sorted({k for v in stages.values() for k in v}, key=_stage_order)
    lines.append("| stage | " + " | ".join(stages) + " |")
    lines.append("|---|" + "---|" * len(stages))
    for name in names:
        lines.append(f"| {name} | " + " | ".join(
            _fmt(v.get(name), ".3g" if name != "rollout calls" else ".0f") for v in stages.values())
            + " |")
    return "\n".join(lines)


def _stage_order(name: str) -> int:
    order = ["evaluate total", "warm start (periodic orbit)", "periodic orbit", "backend total",
             "initial MuJoCo states", "rollout (C, GIL released)", "reference + ctrl arrays",
             "CycleMeter.add", "python reduction (rest of simulate)", "rollout calls"]
    return order.index(name) if name in order else len(order)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="small sample, < 3 minutes")
    parser.add_argument("--json", nargs="?", const="-", metavar="PATH",
                        help="also write the results as JSON (to PATH, or stdout)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the grid sample")
    args = parser.parse_args(argv)
    plan = QUICK if args.quick else FULL
    t0 = time.perf_counter()
    result = measure_all(plan, args.seed,
                         lambda msg: print(f"[{time.perf_counter() - t0:6.1f} s] {msg}",
                                           file=sys.stderr, flush=True))
    result["wall_s"] = time.perf_counter() - t0
    print(markdown(result))
    print(f"\n(benchmark wall time {result['wall_s']:.0f} s)")
    if args.json == "-":
        print(json.dumps(result, indent=1))
    elif args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
