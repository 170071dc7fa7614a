"""The budget study's stages: error against simulations spent, on the perfect-tracking model.

* ``budget``: grids of increasing resolution (:data:`snakemj.study.budget.BUDGET_GRIDS`),
  the surrogate (PA) of each, and NSGA-II over many seeds with every generation's
  population front and simulated gaits recorded (both readouts of
  :mod:`snakemj.study.budget`);
* ``budget-sweep``: NSGA-II at equal budgets with different populations, both readouts.

Each stage is cached like every other (:func:`snakemj.pipeline.cache.cached_stage`).
"""

from __future__ import annotations

import dataclasses
import functools

from snakemj.params import Robot
from snakemj.pipeline.parallel import Job, pa_job, run_stages
from snakemj.pipeline.reference_io import front_dict
from snakemj.pipeline.reference_study import StageContext, cores, kinematic_objective
from snakemj.study import budget as budget_mod
from snakemj.study.grid import GridData, known_front


def budget_stage(ctx: StageContext, friction: str) -> dict:
    """Grids, PA and NSGA-II histories on the kinematic model (fronts, not yet scored)."""
    s = ctx.settings
    robot = ctx.config.robot_for(friction)  # type: ignore[attr-defined]
    grids, jobs = [], []
    for nodes in s.budget_grids:
        spec = budget_mod.grid_spec(nodes, ctx.space)
        data = ctx.kinematic_grid(spec, robot, f"budget grid {friction} {'x'.join(map(str, nodes))}")
        front = known_front(data)
        jobs += [_pa_job(ctx, friction, data, seed, robot) for seed in s.budget_pa_seeds]
        grids.append({"nodes": list(nodes), "evaluations": spec.size,
                      "front": front_dict(front.X, front.power, front.speed)})
    pa = iter(run_stages(ctx, jobs, cores(ctx.nthread)))  # NSGA-II on surrogates: processes
    for g in grids:
        g["pa"] = [next(pa) for _ in s.budget_pa_seeds]
    label = f"budget NSGA-II {friction} (kinematic)"
    settings = {"stage": "budget-nsga2", "model": ctx.kinematic_settings(robot),
                "seeds": list(s.budget_seeds), "pop": s.budget_pop, "gen": s.budget_gen,
                "v_max": ctx.config.v_max, "space": dataclasses.asdict(ctx.space),
                "readouts": list(budget_mod.READOUTS)}

    def compute() -> dict:  # the seeds split over the cores: threads would share one (the GIL)
        make = functools.partial(kinematic_objective, robot, ground=ctx.kinematic_ground,
                                 nthread=1)
        histories = budget_mod.nsga2_histories_parallel(
            make, seeds=s.budget_seeds, workers=cores(ctx.nthread), pop_size=s.budget_pop,
            n_gen=s.budget_gen, v_max=ctx.config.v_max, space=ctx.space,  # type: ignore[attr-defined]
            on_generation=lambda g: ctx.report(label, 1, s.budget_gen))
        return {"seeds": list(s.budget_seeds),
                "evaluations": [g.evaluations for g in histories[0]],
                "fronts": [[[g.power.tolist(), g.speed.tolist()] for g in h] for h in histories],
                "simulated": [[g.simulated.T.tolist() for g in h] for h in histories]}

    nsga2 = ctx.stage("budget", label, settings, compute, s.budget_gen)
    return {"grids": grids, "nsga2": nsga2, "sweep": sweep_stage(ctx, friction)}


def sweep_stage(ctx: StageContext, friction: str) -> list[dict]:
    """NSGA-II at equal budgets with different populations (kinematic model), both readouts.

    One stage per (population, generations) of ``ReferenceSettings.sweep``; each stores, per
    seed, the final population's front and the front of every gait the run simulated.
    """
    s = ctx.settings
    robot = ctx.config.robot_for(friction)  # type: ignore[attr-defined]
    out = []
    for pop, gen in s.sweep:
        label = f"sweep NSGA-II {friction} {pop}x{gen} (kinematic)"
        settings = {"stage": "budget-sweep", "model": ctx.kinematic_settings(robot),
                    "seeds": list(s.sweep_seeds), "pop": pop, "gen": gen,
                    "v_max": ctx.config.v_max, "space": dataclasses.asdict(ctx.space)}

        def compute(pop: int = pop, gen: int = gen, label: str = label) -> dict:
            make = functools.partial(kinematic_objective, robot, ground=ctx.kinematic_ground,
                                     nthread=1)
            histories = budget_mod.nsga2_histories_parallel(
                make, seeds=s.sweep_seeds, workers=cores(ctx.nthread), pop_size=pop, n_gen=gen,
                v_max=ctx.config.v_max, space=ctx.space,  # type: ignore[attr-defined]
                on_generation=lambda g: ctx.report(label, 1, gen))
            runs = []
            for h in histories:
                archive = budget_mod.archive_front([g.simulated for g in h])
                runs.append({"population": h[-1].front.T.tolist(), "archive": archive.T.tolist(),
                             "evaluations": h[-1].evaluations})
            return {"pop_size": pop, "n_gen": gen, "seeds": list(s.sweep_seeds), "runs": runs}

        out.append(ctx.stage("budget-sweep", label, settings, compute, gen))
    return out


def _pa_job(ctx: StageContext, friction: str, data: GridData, seed: int, robot: Robot) -> Job:
    cfg = ctx.config
    label = f"budget PA {friction} {'x'.join(map(str, data.spec.shape))} seed {seed}"
    settings = {"stage": "budget-pa", "grid": data.metadata["settings"], "seed": seed,
                "method": cfg.surrogate_method, "pop": cfg.pa_pop, "gen": cfg.pa_gen,  # type: ignore[attr-defined]
                "v_max": cfg.v_max, "space": dataclasses.asdict(data.spec.extent)}  # type: ignore[attr-defined]
    work = functools.partial(pa_job, data.spec.axes, data.objectives(),
                             method=cfg.surrogate_method, pop=cfg.pa_pop, gen=cfg.pa_gen,  # type: ignore[attr-defined]
                             seed=seed, v_max=cfg.v_max, space=data.spec.extent,  # type: ignore[attr-defined]
                             robot=robot, ground=ctx.kinematic_ground)
    return Job("budget-pa", label, settings, work)
