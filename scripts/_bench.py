"""What the benchmark scripts share: options, clocks, the grid, the step floor and the writer.

Every ``scripts/benchmark*.py`` imports this module from its own folder (Python puts a
script's folder first on ``sys.path``), times the engine through its public interface
(:class:`snakemj.engine.timings.Timings` and the functions it names) and writes its results
with :func:`write_outputs`. Each takes the options of :func:`add_options`: ``--out``,
``--repeats`` and ``--quick`` (tiny sizes and one repeat, the results printed only unless
``--out`` names a folder), which ``.ci/run slow`` runs. What ``benchmark.py`` and the scripts
of its parts (``benchmark_tight``, ``benchmark_mujoco``, ``benchmark_analytic``) share beyond
this, the table of ways to score a gait, is in ``_bench_methods.py``.
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import inspect
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable

import mujoco
import numpy as np
import scipy

from snakemj.engine import mujoco_backend
from snakemj.engine.evaluate import evaluate
from snakemj.engine.evaluation import Evaluation
from snakemj.engine.machine import MachineMeter
from snakemj.engine.timings import Timings
from snakemj.model.mjcf import MODELS_DIR
from snakemj.params import Controller, Robot, Simulation

BENCHMARKS_DIR = Path(__file__).resolve().parents[1] / "renders" / "benchmarks"
# Steps per rollout call of the MuJoCo engine.
CHUNK_STEPS = inspect.signature(mujoco_backend.simulate).parameters["chunk_steps"].default
Log = Callable[[str], None]


# --- options and output ---------------------------------------------------------------

def add_options(parser: argparse.ArgumentParser, *, repeats: int) -> None:
    """The options every benchmark takes: ``--out``, ``--repeats`` and ``--quick``."""
    parser.add_argument("--out", default=None, metavar="DIR",
                        help=f"folder for the .md and .json results, '-' for none (default: "
                             f"{BENCHMARKS_DIR}; with --quick, none)")
    parser.add_argument("--repeats", type=int, default=repeats,
                        help="interleaved repeats (default: %(default)s; --quick: 1)")
    parser.add_argument("--quick", action="store_true",
                        help="tiny sizes and one repeat, to check that the script runs")


def parse(parser: argparse.ArgumentParser, argv: list[str] | None) -> argparse.Namespace:
    """Parse ``argv``; under ``--quick`` one repeat and, unless ``--out`` is given, no files."""
    args = parser.parse_args(argv)
    if args.quick:
        args.repeats = 1
    if args.out is None:
        args.out = "-" if args.quick else str(BENCHMARKS_DIR)
    if args.repeats < 1:
        parser.error(f"--repeats must be >= 1, got {args.repeats}")
    return args


def write_outputs(name: str, text: str, result: dict, out: str) -> None:
    """Print ``text`` and write ``<out>/<name>.md`` and ``<out>/<name>.json``.

    Args:
        out: the folder (created), or "-" to print only.
    """
    print(text)
    if out == "-":
        return
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{name}.md").write_text(text.rstrip("\n") + "\n")
    with open(folder / f"{name}.json", "w") as f:
        json.dump(result, f, indent=1)
    print(f"wrote {folder / name}.md and .json", file=sys.stderr)


def fmt(x: float | None, spec: str = ".3g") -> str:
    """``x`` formatted by ``spec`` for a table cell; "-" for None or a non-finite float."""
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def stamped_log(t0: float) -> Log:
    """A progress logger to stderr, each line stamped with the seconds since ``t0``."""
    return lambda msg: print(f"[{time.perf_counter() - t0:6.1f} s] {msg}", file=sys.stderr,
                             flush=True)


# --- clocks and medians ---------------------------------------------------------------

class Clock:
    """Wall time and CPU time of this process (all threads), s, since construction."""

    def __init__(self) -> None:
        self.wall0, self.cpu0 = time.perf_counter(), time.process_time()

    def read(self) -> tuple[float, float]:
        return time.perf_counter() - self.wall0, time.process_time() - self.cpu0


def median_ratio(a: list[float], b: list[float]) -> float:
    """The median of the per-repeat ratios a[i] / b[i]."""
    return statistics.median(x / y for x, y in zip(a, b, strict=True))


def timed(fn: Callable[[], Any], *, repeats: int, cheap_s: float) -> tuple[float, float, Any]:
    """Median wall and CPU time of fn() over repeats (one run unless shorter than cheap_s)."""
    clock = Clock()
    out = fn()
    runs = [clock.read()]
    while runs[0][0] < cheap_s and len(runs) < repeats:
        clock = Clock()
        out = fn()
        runs.append(clock.read())
    return statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs), out


def per_gait(fn: Callable[[], Any], n: int) -> tuple[np.ndarray, Any]:
    """(2,) wall and CPU s per gait of one call fn() on n gaits, and its result."""
    clock = Clock()
    out = fn()
    return np.array(clock.read()) / n, out


def rel_err(x: np.ndarray, ref: np.ndarray) -> np.ndarray:
    """|x - ref| / |ref|, elementwise."""
    return np.abs(np.asarray(x, float) - ref) / np.abs(ref)


def repeat_inner(fn: Callable[[], tuple[np.ndarray, Any]], *, repeats: int,
                 cheap_s: float) -> tuple[np.ndarray, Any]:
    """Like :func:`timed` for a fn that times itself: median (wall, CPU) and its result."""
    t, out = fn()
    runs = [np.asarray(t).reshape(2)]
    while runs[0][0] < cheap_s and len(runs) < repeats:
        t, out = fn()
        runs.append(np.asarray(t).reshape(2))
    return np.median(runs, axis=0), out


# --- gaits ----------------------------------------------------------------------------

def report_grid() -> np.ndarray:
    """The 30 x 30 x 10 grid of the graphical method, (9000, 3) in rad, rad, rad/s."""
    a = np.radians(np.arange(3.0, 90.0 + 1e-9, 3.0))
    b = np.radians(np.arange(6.0, 180.0 + 1e-9, 6.0))
    w = np.arange(0.5, 5.0 + 1e-9, 0.5)
    return np.stack(np.meshgrid(a, b, w, indexing="ij"), axis=-1).reshape(-1, 3)


def grid_sample(n: int, seed: int) -> np.ndarray:
    """(n, 3) gaits of the report's grid drawn without replacement by ``seed``."""
    grid = report_grid()
    return grid[np.random.default_rng(seed).choice(len(grid), n, replace=False)]


def degrees(gaits: np.ndarray) -> list:
    """(B, 3) gaits as JSON rows: alpha and beta in degrees, omega in rad/s."""
    return np.column_stack([np.degrees(gaits[:, :2]), gaits[:, 2]]).round(6).tolist()


# --- the host -------------------------------------------------------------------------

def cpu_name() -> str:
    """The processor's model name (``/proc/cpuinfo``), or what platform says."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


_BARE_LOOP = """
import sys, time, mujoco
model = mujoco.MjModel.from_xml_path(sys.argv[1]); data = mujoco.MjData(model)
data.ctrl[:] = 0.01
mujoco.mj_step(model, data, nstep=1000)
t0 = time.perf_counter(); mujoco.mj_step(model, data, nstep=int(sys.argv[2]))
print(time.perf_counter() - t0)
"""


def machine_ceiling(nstep: int, repeats: int = 3, ground: str = "viscous") -> dict:
    """Throughput of two bare-step processes at once over one process (median of repeats).

    Each process runs ``nstep`` mj_step calls on the committed model of ``ground``; the ratio
    2 t_1 / t_2 is what the machine gives two independent workers, the ceiling of a
    2-thread speed-up. Also returns the share of CPU time stolen by the hypervisor
    while the pairs ran.
    """
    path = str(MODELS_DIR / f"snake6_{ground}_sliding.xml")
    cmd = [sys.executable, "-c", _BARE_LOOP, path, str(nstep)]

    def run(k: int) -> float:
        procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True) for _ in range(k)]
        return max(float(p.communicate()[0]) for p in procs)

    singles, pairs = [], []
    meter = MachineMeter()
    for _ in range(repeats):
        singles.append(run(1))
        pairs.append(run(2))
    return {"nstep": nstep, "one_s": statistics.median(singles), "two_s": statistics.median(pairs),
            "speedup": 2 * statistics.median(singles) / statistics.median(pairs),
            "steal_share": meter.read()["steal_share"] or 0.0}


def machine(load_start: tuple[float, float, float]) -> dict:
    """The host and the library versions, with the load average at ``load_start`` and now."""
    return {
        "cpus": os.cpu_count(), "cpu": cpu_name(), "python": platform.python_version(),
        "mujoco": mujoco.__version__, "numpy": np.__version__, "scipy": scipy.__version__,
        "loadavg_start": list(load_start), "loadavg_end": list(os.getloadavg()),
    }


def load_average() -> float:
    """The 1-minute load average (the host's other work), 0 where there is none."""
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0


# --- the MuJoCo engine's step plan and the bare-step floor -------------------------------

@dataclasses.dataclass(frozen=True)
class EnginePlan:
    """What the MuJoCo engine did for B gaits, in the caller's order (recorded, not re-derived)."""

    gaits: np.ndarray  # (B, 3)
    y0: np.ndarray  # (B, 2n+4) analytic start state at t = 0
    dt: np.ndarray  # (B,) s
    half: np.ndarray  # (B,) steps per half cycle
    settle: np.ndarray  # (B,) settling steps
    rollout_steps: int  # gait-steps summed over every rollout call

    def steps(self, ev: Evaluation) -> np.ndarray:
        """(B,) steps the engine took: whole rollout chunks up to the last measured boundary."""
        halves = np.where(np.isfinite(ev.cycles), np.round(2 * ev.cycles), 0).astype(np.int64)
        need = self.settle + halves * self.half + 1
        return -(-need // CHUNK_STEPS) * CHUNK_STEPS

    def take(self, i: int) -> "EnginePlan":
        """Gait i as a plan of one."""
        sl = slice(i, i + 1)
        return EnginePlan(self.gaits[sl], self.y0[sl], self.dt[sl], self.half[sl],
                          self.settle[sl], 0)


def recorded_evaluate(gaits: np.ndarray, **options: Any) -> tuple[Evaluation, EnginePlan]:
    """evaluate(backend="mujoco", ...) and the step plan and start states it ran (its Timings)."""
    timings = Timings()
    ev = evaluate(gaits, backend="mujoco", timings=timings, **options)
    G, y0, dt, half, settle = (np.concatenate([getattr(p, k) for p in timings.plans])
                               for k in ("gaits", "state", "dt", "half", "settle"))
    # evaluate() reorders gaits by period; put the records back in the caller's order.
    where = {tuple(g): i for i, g in enumerate(G)}
    order = np.array([where[tuple(g)] for g in ev.gaits])
    return ev, EnginePlan(G[order], y0[order], dt[order], half[order], settle[order],
                          timings.counts.get("rollout steps", 0))


def plan_models(ground: str, plan: EnginePlan, robot: Robot) -> tuple[list, np.ndarray]:
    """One compiled model per gait of the plan, with its step, and their MuJoCo start states."""
    base = mujoco_backend.compiled_model(robot, ground, Controller(), Simulation().integrator)
    states = mujoco_backend.initial_mujoco_state(base, plan.y0, plan.gaits, robot)
    models = []
    for b in range(len(plan.gaits)):
        model = copy.copy(base)
        model.opt.timestep = plan.dt[b]
        models.append(model)
    return models, states


def bare_steps(ground: str, plan: EnginePlan, steps: np.ndarray, robot: Robot) -> np.ndarray:
    """(B, 2) wall and CPU s of mj_step(nstep=steps[b]) from the engine's start state, ctrl 0."""
    models, states = plan_models(ground, plan, robot)
    data = mujoco.MjData(models[0])
    out = np.empty((len(models), 2))
    for b, model in enumerate(models):
        mujoco.mj_setState(model, data, states[b], mujoco_backend.STATE_SPEC)
        data.ctrl[:] = 0.0
        clock = Clock()
        mujoco.mj_step(model, data, nstep=int(steps[b]))
        out[b] = clock.read()
    return out
