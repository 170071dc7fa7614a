"""The environments' two ratio targets, as medians of interleaved repeats.

Every repeat runs, back to back on the same model (the default Setup's MJCF at the
environment's physics step) and the same random actions:

1. MuJoCo's threaded rollout alone: one ``mujoco.rollout`` call over every physics step
   the vector environment takes, with its thread count and the controls it applied
   (the floor);
2. :class:`snakemj.envs.SnakeVectorEnv`: one threaded rollout per control step, the
   actions turned into rates, the reward metered and the observations built;
3. Gymnasium's ``SyncVectorEnv`` over the single :class:`snakemj.envs.SnakeEnv`.

and forms within the repeat: overhead = vector env's wall per physics step / the
rollout's (target <= 1.3), speed-up = vector env's steps per second / SyncVectorEnv's
(target >= 1.5). The medians over repeats are reported.

Usage: ``python scripts/benchmark_envs.py [--envs 16] [--threads 2] [--steps 50]
[--repeats 5] [--quick] [--out DIR]``; the results go to ``renders/benchmarks/benchmark_envs.{md,json}``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import gymnasium
import mujoco
import numpy as np
from mujoco import rollout

import _bench as bench
from snakemj.engine.setup import Setup
from snakemj.envs import EnvConfig, SnakeEnv, SnakeVectorEnv

OVERHEAD_TARGET = 1.3  # vector env / rollout, wall per physics step
SPEEDUP_TARGET = 1.5  # vector env / SyncVectorEnv, steps per second


def recorded_controls(vec: SnakeVectorEnv, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The start (B, nstate) and the kp actuators' rates per physics step (B, S K, nu) of a run.

    Replayed in one rollout call, they move the snakes as the environment does (the kd
    references aside, which the environment sets at each control step), so that the
    floor simulates the same contacts and motion.
    """
    batch = vec.batch
    vec.reset(seed=0)
    start = batch.state.copy()
    kp = 1 + batch.model.nq + batch.model.nv + batch.lay.kp_act
    ctrl = np.zeros((vec.num_envs, len(actions), batch.model.nu))
    for i, a in enumerate(actions):
        before = batch.state[:, kp].copy()
        vec.step(a)
        ctrl[:, i, batch.lay.kp_ctrl] = (batch.state[:, kp] - before) / vec.config.control_dt
    return start, np.repeat(ctrl, batch.K, axis=1)


def time_rollout(vec: SnakeVectorEnv, start: np.ndarray, ctrl: np.ndarray, nthread: int) -> float:
    """Wall seconds of one threaded rollout over the vector env's physics steps."""
    model = vec.batch.model
    datas = [mujoco.MjData(model) for _ in range(max(nthread, 1))]
    with rollout.Rollout(nthread=nthread if nthread > 1 else 0) as pool:
        t = time.perf_counter()
        pool.rollout(model, datas, start, ctrl)
        return time.perf_counter() - t


def time_env(env, actions: np.ndarray) -> float:
    """Wall seconds of ``len(actions)`` steps of a vector env from a seeded reset."""
    env.reset(seed=0)
    t = time.perf_counter()
    for a in actions:
        env.step(a)
    return time.perf_counter() - t


def measure(n_envs: int, nthread: int, steps: int, repeats: int) -> dict:
    """The repeats' figures and their medians."""
    setup, config = Setup(), EnvConfig(horizon=1e6)
    vec = SnakeVectorEnv(n_envs, setup, config, nthread=nthread)
    sync = gymnasium.vector.SyncVectorEnv([lambda: SnakeEnv(setup, config)] * n_envs)
    # Small actions about the straight pose: the snake swims, nothing diverges.
    actions = np.random.default_rng(0).uniform(-0.2, 0.2, (steps, n_envs, setup.robot.n_links - 1))
    physics_steps = n_envs * steps * vec.batch.K
    time_env(vec, actions[:2]), time_env(sync, actions[:2])  # warm up
    start, ctrl = recorded_controls(vec, actions)
    rows = []
    for _ in range(repeats):
        roll = time_rollout(vec, start, ctrl, nthread)
        wall_vec = time_env(vec, actions)
        wall_sync = time_env(sync, actions)
        rows.append({"rollout_us_per_physics_step": 1e6 * roll / physics_steps,
                     "vector_us_per_physics_step": 1e6 * wall_vec / physics_steps,
                     "vector_steps_per_s": n_envs * steps / wall_vec,
                     "sync_steps_per_s": n_envs * steps / wall_sync,
                     "overhead": wall_vec / roll, "speedup": wall_sync / wall_vec})
    medians = {key: statistics.median(r[key] for r in rows) for key in rows[0]}
    return {"envs": n_envs, "threads": nthread, "control_steps": steps,
            "physics_steps_per_control_step": vec.batch.K, "physics_dt_s": vec.batch.dt,
            "repeats": rows, "median": medians,
            "targets": {"overhead_at_most": OVERHEAD_TARGET, "speedup_at_least": SPEEDUP_TARGET},
            "cpus": os.cpu_count()}


def markdown(result: dict) -> str:
    """The medians as a short table."""
    m = result["median"]
    ok = lambda good: "met" if good else "missed"  # noqa: E731
    return "\n".join([
        "# Environments against the rollout floor and SyncVectorEnv",
        "",
        f"{result['envs']} snakes, {result['threads']} rollout threads, "
        f"{result['control_steps']} control steps of {result['physics_steps_per_control_step']} "
        f"physics steps ({1e3 * result['physics_dt_s']:.3f} ms), medians of "
        f"{len(result['repeats'])} interleaved repeats.",
        "",
        "| figure | value | target |",
        "|---|---|---|",
        f"| rollout alone, us per physics step | {m['rollout_us_per_physics_step']:.2f} | |",
        f"| SnakeVectorEnv, us per physics step | {m['vector_us_per_physics_step']:.2f} | |",
        f"| overhead (vector env / rollout) | {m['overhead']:.3f} | <= {OVERHEAD_TARGET} "
        f"({ok(m['overhead'] <= OVERHEAD_TARGET)}) |",
        f"| SnakeVectorEnv, env steps per s | {m['vector_steps_per_s']:.0f} | |",
        f"| SyncVectorEnv, env steps per s | {m['sync_steps_per_s']:.0f} | |",
        f"| speed-up (vector env / SyncVectorEnv) | {m['speedup']:.2f} | >= {SPEEDUP_TARGET} "
        f"({ok(m['speedup'] >= SPEEDUP_TARGET)}) |",
        "",
    ])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, default=16)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--steps", type=int, default=50)
    bench.add_options(parser, repeats=5)
    args = bench.parse(parser, argv)
    if args.quick:
        args.envs, args.steps = 2, 4
    result = measure(args.envs, args.threads, args.steps, args.repeats)
    bench.write_outputs("benchmark_envs", markdown(result), result, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
