"""Cross-validation of the backends against each other and against physical invariants.

:func:`cross_validation` returns rows of data (no printing); the command line
formats them as a table.
"""

from __future__ import annotations

import concurrent.futures
import copy
import dataclasses
from typing import Callable

import numpy as np

from snakemj.engine.evaluate import evaluate
from snakemj.engine.evaluation import Evaluation
from snakemj.engine.evaluators import Evaluator
from snakemj.params import FRICTION_CASES, Controller, Gait, Robot, Simulation

Progress = Callable[[str, int, int], None]  # (block label, runs just done, runs in the block)

# Gaits spread over the bounds of eq. 24 (corners, centre and typical optima).
VALIDATION_GAITS_DEG: tuple[tuple[float, float, float], ...] = (
    (3.0, 6.0, 0.5),
    (15.0, 60.0, 1.0),
    (25.0, 70.0, 2.0),
    (30.0, 60.0, 3.0),
    (45.0, 120.0, 2.5),
    (60.0, 30.0, 5.0),
    (90.0, 180.0, 5.0),
    (90.0, 6.0, 0.5),
)


@dataclasses.dataclass(frozen=True)
class ValidationRow:
    """One gait, one friction case: each backend's power (W) and speed (m/s)."""

    friction: str
    alpha_deg: float
    beta_deg: float
    omega: float
    power: dict  # backend label -> W
    speed: dict  # backend label -> m/s
    balance: float  # |mean input power / mean dissipated power - 1| (MuJoCo viscous)
    # backend label -> ok | not_steady | unstable (empty where the runs do not record it)
    status: dict = dataclasses.field(default_factory=dict)

    def steady(self, *labels: str) -> bool:
        """Whether the runs ``labels`` all passed the steady-state test (True if unrecorded)."""
        return all(self.status.get(k, "ok") == "ok" for k in labels)

    def rel(self, a: str, b: str, what: str) -> float:
        """Relative difference (a - b) / |b| of ``what`` ('power' or 'speed')."""
        x, y = getattr(self, what)[a], getattr(self, what)[b]
        return (x - y) / abs(y) if y != 0 else float("nan")

    def as_dict(self) -> dict:
        """The row as a JSON-ready dict (NaN stays NaN: write it with :func:`snakemj.files.dumps`)."""
        return dataclasses.asdict(self)


LABELS = ("mujoco-contact", "mujoco-viscous", "analytic", "kinematic")
VISCOUS_RUNS = len(LABELS) * len(FRICTION_CASES)  # evaluate() calls of cross_validation


def _ticker(progress: Progress | None, label: str, total: int):
    """A pass-through that reports one run done to ``progress`` (if any)."""
    def tick(value):
        if progress is not None:
            progress(label, 1, total)
        return value
    return tick


def _run_all(calls: dict, evaluator: Evaluator | None, tick) -> dict:
    """The runs ``{key: call}`` as ``{key: Evaluation}``, ticked in order as each is taken.

    In this process one after the other, each on all the cores; on a cluster
    (:attr:`~snakemj.engine.evaluators.Evaluator.side_by_side`) all at once, one calling
    thread each, so that the cluster's workers run them side by side.
    """
    if evaluator is None or not evaluator.side_by_side:
        return {label: tick(call()) for label, call in calls.items()}
    with concurrent.futures.ThreadPoolExecutor(len(calls)) as pool:
        futures = {label: pool.submit(call) for label, call in calls.items()}
        return {label: tick(future.result()) for label, future in futures.items()}


def cross_validation(
    robot: Robot = Robot(),
    *,
    gaits_deg=VALIDATION_GAITS_DEG,
    sim: Simulation = Simulation(),
    controller: Controller = Controller(),
    nthread: int | None = None,
    progress: Progress | None = None,
    evaluator: Evaluator | None = None,
) -> list[ValidationRow]:
    """Evaluate every gait with every backend, in both friction cases.

    Args:
        robot: the robot (its ``friction`` is replaced by each case in turn).
        gaits_deg (Sequence[tuple[float, float, float]]): (alpha deg, beta deg,
            omega rad/s) of each gait.
        sim: simulation and measurement settings.
        controller: joint PD gains of the closed-loop backends (MuJoCo, analytic).
        nthread: MuJoCo threads (default: all cores); does not change results.
        progress: called with ("viscous", 1, VISCOUS_RUNS) after each backend's run.
        evaluator: where the closed-loop runs (MuJoCo's and the analytic PD loop) are
            simulated, all of them at once (:mod:`snakemj.engine.evaluators`; None: this
            process, one after the other); the perfect-tracking runs stay here. The
            numbers are the same bit for bit.

    Returns:
        One :class:`ValidationRow` per (friction case, gait).
    """
    gaits = [Gait.from_degrees(*g) for g in gaits_deg]
    rows: list[ValidationRow] = []
    loop = dict(sim=sim, controller=controller)
    run = evaluate if evaluator is None else evaluator
    tick = _ticker(progress, "viscous", VISCOUS_RUNS)
    calls = {}
    for friction in FRICTION_CASES:
        r = dataclasses.replace(robot, friction=friction)
        calls |= {
            (friction, "mujoco-contact"): lambda r=r: run(gaits, r, ground="contact",
                                                          nthread=nthread, **loop),
            (friction, "mujoco-viscous"): lambda r=r: run(gaits, r, ground="viscous",
                                                          nthread=nthread, **loop),
            (friction, "analytic"): lambda r=r: run(gaits, r, backend="analytic", **loop),
            (friction, "kinematic"): lambda r=r: evaluate(gaits, r, backend="kinematic"),
        }
    done = _run_all(calls, evaluator, tick)
    for friction in FRICTION_CASES:
        runs = {label: done[friction, label] for label in LABELS}
        visc = runs["mujoco-viscous"]
        for i, g in enumerate(gaits_deg):
            rows.append(
                ValidationRow(
                    friction=friction, alpha_deg=g[0], beta_deg=g[1], omega=g[2],
                    power={k: float(v.power[i]) for k, v in runs.items()},
                    speed={k: float(v.speed[i]) for k, v in runs.items()},
                    balance=float(abs(visc.power[i] / visc.dissipated[i] - 1.0)),
                )
            )
    return rows


def format_table(rows: list[ValidationRow]) -> str:
    """Markdown table: power and speed per backend and the relative differences."""
    head = (
        "| friction | alpha deg | beta deg | omega rad/s | P contact W | P viscous W | P analytic W "
        "| P kinematic W | v contact m/s | v analytic m/s | dP viscous/analytic | dv viscous/analytic "
        "| dP contact/analytic | dv contact/analytic | P/dissipation - 1 |"
    )
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        lines.append(
            f"| {r.friction} | {r.alpha_deg:g} | {r.beta_deg:g} | {r.omega:g} "
            f"| {r.power['mujoco-contact']:.5g} | {r.power['mujoco-viscous']:.5g} "
            f"| {r.power['analytic']:.5g} | {r.power['kinematic']:.5g} "
            f"| {r.speed['mujoco-contact']:.5g} | {r.speed['analytic']:.5g} "
            f"| {r.rel('mujoco-viscous', 'analytic', 'power'):.1e} "
            f"| {r.rel('mujoco-viscous', 'analytic', 'speed'):.1e} "
            f"| {r.rel('mujoco-contact', 'analytic', 'power'):.1e} "
            f"| {r.rel('mujoco-contact', 'analytic', 'speed'):.1e} | {r.balance:.1e} |"
        )
    return "\n".join(lines)


def worst_case(rows: list[ValidationRow], a: str, b: str, *, min_speed: float = 0.1) -> dict:
    """Largest |relative difference| of power and speed between labels a and b.

    Over the rows that move (|v_b| > min_speed) and where both runs are steady: a run
    that is not on its orbit has no steady value to compare. ``unsteady`` counts the
    moving rows left out for that, and ``unsteady_power``, ``unsteady_speed`` are the
    largest differences among them (NaN where there are none).
    """
    moving = [r for r in rows if abs(r.speed[b]) > min_speed]
    steady = [r for r in moving if r.steady(a, b)]
    left = [r for r in moving if not r.steady(a, b)]

    def largest(group: list[ValidationRow], what: str) -> float:
        return max((abs(r.rel(a, b, what)) for r in group), default=float("nan"))

    return {"power": largest(steady, "power"), "speed": largest(steady, "speed"),
            "rows": len(steady), "unsteady": len(left),
            "unsteady_power": largest(left, "power"), "unsteady_speed": largest(left, "speed")}


# --- the coulomb ground -----------------------------------------------------------------

COULOMB_LABELS = ("mujoco-coulomb", "analytic", "kinematic", "kinematic-steady")
# The Coulomb block's runs: the labels' in both cases, then the normal forces and the
# regularisation ladder of each case (the command line reports the last two itself).
COULOMB_RUNS = (len(COULOMB_LABELS) + 2) * len(FRICTION_CASES)
STEADY_CYCLES = 80.0  # cycles at most for the perfect-tracking runs that were not steady


def coulomb_validation(
    robot: Robot = Robot(),
    *,
    gaits_deg=VALIDATION_GAITS_DEG,
    sim: Simulation = Simulation(),
    controller: Controller = Controller(),
    nthread: int | None = None,
    progress: Progress | None = None,
    evaluator: Evaluator | None = None,
) -> list[ValidationRow]:
    """MuJoCo's ``coulomb`` ground against the analytic Coulomb friction model, both cases.

    The analytic model (:mod:`snakemj.physics.coulomb`) shares no code with MuJoCo's
    contact solver: the same chain, the elliptic Coulomb law at each link centre with
    N = m g, under the PD loop (``analytic``) and with the joints prescribed (``kinematic``).

    Returns:
        One :class:`ValidationRow` per (friction case, gait), labelled by
        :data:`COULOMB_LABELS`; ``balance`` is MuJoCo's |mean input power / mean power
        dissipated by friction - 1|, ``status`` each run's. A Coulomb gait can relax slowly
        (alpha 60 deg, beta 30 deg, omega 5 rad/s when sliding: a disturbance keeps 0.83-0.86
        of itself per cycle), so a run that starts off its orbit (the PD loop, whose lag
        shifts its orbit from the perfect-tracking one) may end ``not_steady`` within
        ``sim.max_cycles``; :func:`worst_case` leaves such rows out. ``kinematic-steady``
        is the perfect-tracking model run again, where it was not steady, for up to
        STEADY_CYCLES cycles: the steady value those rows can be compared with.
        ``progress`` is called with ("coulomb", 1, COULOMB_RUNS) after each run.
        ``evaluator`` simulates the closed-loop runs as in :func:`cross_validation`.
    """
    gaits = [Gait.from_degrees(*g) for g in gaits_deg]
    rows: list[ValidationRow] = []
    loop = dict(sim=sim, controller=controller)
    run = evaluate if evaluator is None else evaluator
    tick = _ticker(progress, "coulomb", COULOMB_RUNS)
    calls = {}
    for friction in FRICTION_CASES:
        r = dataclasses.replace(robot, friction=friction)
        calls |= {
            (friction, "mujoco-coulomb"): lambda r=r: run(gaits, r, ground="coulomb",
                                                          nthread=nthread, **loop),
            (friction, "analytic"): lambda r=r: run(gaits, r, backend="analytic",
                                                    ground="coulomb", **loop),
            (friction, "kinematic"): lambda r=r: evaluate(gaits, r, backend="kinematic",
                                                          ground="coulomb", sim=sim),
        }
    done = _run_all(calls, evaluator, tick)
    for friction in FRICTION_CASES:
        r = dataclasses.replace(robot, friction=friction)
        runs = {label: done[friction, label]
                for label in ("mujoco-coulomb", "analytic", "kinematic")}
        runs["kinematic-steady"] = tick(_steady_kinematic(r, sim, runs["kinematic"]))
        mj = runs["mujoco-coulomb"]
        for i, g in enumerate(gaits_deg):
            rows.append(ValidationRow(
                friction=friction, alpha_deg=g[0], beta_deg=g[1], omega=g[2],
                power={k: float(v.power[i]) for k, v in runs.items()},
                speed={k: float(v.speed[i]) for k, v in runs.items()},
                balance=float(abs(mj.power[i] / mj.dissipated[i] - 1.0)),
                status={k: str(v.status[i]) for k, v in runs.items()}))
    return rows


def _steady_kinematic(robot: Robot, sim: Simulation, kinematic: Evaluation) -> Evaluation:
    """``kinematic`` with its unsteady gaits run again for up to STEADY_CYCLES cycles."""
    again = np.flatnonzero(kinematic.status == "not_steady")
    if not again.size:
        return kinematic
    longer = dataclasses.replace(sim, max_cycles=max(sim.max_cycles, STEADY_CYCLES))
    redo = evaluate(kinematic.gaits[again], robot, backend="kinematic", ground="coulomb",
                    sim=longer)
    keep = np.flatnonzero(kinematic.status != "not_steady")
    order = np.argsort(np.concatenate([keep, again]))
    return Evaluation.concatenate([kinematic.take(keep), redo]).take(order)


def format_coulomb_table(rows: list[ValidationRow]) -> str:
    """Markdown table of :func:`coulomb_validation`: power, speed and relative differences."""
    head = ("| friction | alpha deg | beta deg | omega rad/s | P MuJoCo W | P analytic W "
            "| P kinematic W | v MuJoCo m/s | v analytic m/s | dP MuJoCo/analytic "
            "| dv MuJoCo/analytic | P/dissipation - 1 | not steady |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        lines.append(
            f"| {r.friction} | {r.alpha_deg:g} | {r.beta_deg:g} | {r.omega:g} "
            f"| {r.power['mujoco-coulomb']:.5g} | {r.power['analytic']:.5g} "
            f"| {r.power['kinematic']:.5g} | {r.speed['mujoco-coulomb']:.5g} "
            f"| {r.speed['analytic']:.5g} "
            f"| {r.rel('mujoco-coulomb', 'analytic', 'power'):.1e} "
            f"| {r.rel('mujoco-coulomb', 'analytic', 'speed'):.1e} | {r.balance:.1e} "
            f"| {', '.join(k for k in COULOMB_LABELS if not r.steady(k)) or '-'} |")
    return "\n".join(lines)


@dataclasses.dataclass(frozen=True)
class NormalForces:
    """Normal force of each link's contact over a gait on the ``coulomb`` ground, in m g."""

    friction: str
    mean: tuple[float, ...]  # per link, time average over the last half of the run
    low: float  # smallest instantaneous value of any link
    high: float  # largest
    total: float  # time average of the sum over links, in n m g (1: the weight is carried)


def normal_forces(gait: Gait, robot: Robot = Robot(), *, seconds: float = 4.0,
                  dt: float = 1.0e-3) -> NormalForces:
    """Simulate a gait on MuJoCo's ``coulomb`` ground from rest and read each contact's normal force.

    The chain starts at rest on the floor (as :func:`evaluate` starts it) and follows the
    gait for ``seconds``; the last half is sampled at every step through
    ``mujoco.mj_contactForce``.
    """
    import mujoco

    from snakemj.engine import analytic_backend, mujoco_backend
    from snakemj.physics.gait import reference_slopes

    G = gait.as_array()[None, :]
    base = mujoco_backend.compiled_model(robot, "coulomb", Controller(), "RK4")
    model = copy.copy(base)  # the cached model is shared: never change its time step
    model.opt.timestep = dt
    data = mujoco.MjData(model)
    state = mujoco_backend.initial_mujoco_state(base, analytic_backend.cold_start(G, robot), G,
                                                robot)[0]
    mujoco.mj_setState(model, data, state, mujoco_backend.STATE_SPEC)
    lay = mujoco_backend.Layout(model, robot.n_links)
    steps = int(round(seconds / dt))
    _, slope, slope_dot = reference_slopes(G, dt, first=0, steps=steps, n_links=robot.n_links)
    ctrl = lay.controls(slope[0], slope_dot[0])
    first = model.body("link0").id
    weight = robot.mass * float(-model.opt.gravity[2])
    force, samples = np.zeros(6), []
    for k in range(steps):
        data.ctrl[:] = ctrl[k]
        mujoco.mj_step(model, data)
        if k >= steps // 2:
            load = np.zeros(robot.n_links)
            for i in range(data.ncon):
                mujoco.mj_contactForce(model, data, i, force)
                load[int(model.geom_bodyid[data.contact[i].geom2]) - first] += force[0]
            samples.append(load / weight)
    s = np.array(samples)
    return NormalForces(friction=robot.friction, mean=tuple(float(x) for x in s.mean(axis=0)),
                        low=float(s.min()), high=float(s.max()),
                        total=float(s.sum(axis=1).mean() / robot.n_links))


REGULARISATION_SCALES = (1.0e-2, 3.0e-3, 1.0e-3, 3.0e-4)  # m/s, v_reg of the analytic Coulomb law


def regularisation_study(
    robot: Robot = Robot(), *, gait: Gait = Gait.from_degrees(30.0, 60.0, 2.0),
    scales: tuple[float, ...] = REGULARISATION_SCALES, sim: Simulation = Simulation(),
) -> list[dict]:
    """The analytic Coulomb model's power and speed as its regularisation velocity shrinks.

    The perfect-tracking model (:func:`snakemj.engine.coulomb_backend.simulate_kinematic`)
    with the law regularised at each v_reg in ``scales`` (largest first), both friction
    cases; each row carries the change from the next larger scale.

    Returns:
        Rows ``{friction, v_reg, power, speed, d_power, d_speed}`` (W, m/s, relative).
    """
    from snakemj.engine import coulomb_backend

    rows: list[dict] = []
    for friction in FRICTION_CASES:
        r = dataclasses.replace(robot, friction=friction)
        previous = None
        for v_reg in scales:
            out = coulomb_backend.simulate_kinematic(gait.as_array()[None, :], r, sim, v_reg)
            p, v = float(out["power"][0]), float(out["speed"][0])
            rows.append({"friction": friction, "v_reg": v_reg, "power": p, "speed": v,
                         "d_power": None if previous is None else p / previous[0] - 1.0,
                         "d_speed": None if previous is None else v / previous[1] - 1.0})
            previous = (p, v)
    return rows
