"""``snakemj validate``: cross-validate the MuJoCo, analytic and kinematic backends.

Eight gaits over the report's bounds, both friction cases, every backend: first on the
report's viscous law (MuJoCo's contact and viscous grounds against eq. 4), then on the Coulomb
coulomb ground (MuJoCo's contacts against the analytic Coulomb friction model), with the normal
forces against m g per link and the analytic model's convergence as its regularisation
velocity shrinks. Prints Markdown tables, the worst relative differences and one closing
line per block, PASS or FAIL against its stated tolerances with the worst case; or, with
--json, the rows and the verdicts as strict JSON (``null`` where a value is undefined).
Exit status 1 when a block fails. Progress goes to stderr: a bar on a terminal, a line per
block otherwise. The Coulomb block takes several minutes.
"""

from __future__ import annotations

import argparse
import sys

from snakemj.cli import EXIT_OK, HelpFormatter
from snakemj.cli.cluster import add_scheduler_option, evaluator_from
from snakemj.cli.options import (
    add_controller_options,
    add_robot_options,
    add_threads_option,
    controller_from,
    robot_from,
)

EXIT_CHECK_FAILED = 1  # a block is over its tolerance
BLOCK_TITLES = {"viscous": "the viscous law (MuJoCo's contact and viscous grounds vs eq. 4)",
                "coulomb": "the coulomb ground (MuJoCo vs the analytic Coulomb model)"}


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register the ``validate`` sub-command."""
    p = subparsers.add_parser(
        "validate", formatter_class=HelpFormatter,
        help="cross-validate the MuJoCo, analytic and kinematic backends; PASS or FAIL",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("--json", action="store_true", help="print the rows and verdicts as JSON")
    p.add_argument("--only", choices=("viscous", "coulomb"), default=None,
                   help="run one block: the viscous law or the coulomb ground")
    add_threads_option(p)
    add_scheduler_option(p, what="the closed-loop runs (MuJoCo and the analytic PD loop)")
    add_robot_options(p, friction=False)
    add_controller_options(p)
    p.set_defaults(func=run)


class Progress:
    """Progress on ``stream``: a tqdm bar per block on a terminal, else a line per block."""

    def __init__(self, stream=None) -> None:
        self.stream = sys.stderr if stream is None else stream
        self.bar = None
        self.block: str | None = None

    def __call__(self, block: str, advance: int, total: int) -> None:
        if block != self.block:
            self.start(block, total)
        if self.bar is not None:
            self.bar.update(advance)

    def start(self, block: str, total: int) -> None:
        """Begin a block of ``total`` runs (a bar, or one line)."""
        self.close()
        self.block = block
        if self.stream.isatty():
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc=block, file=self.stream, leave=True,
                            dynamic_ncols=True, mininterval=1.0, unit="run")
        else:
            print(f"validate: {block} block, {BLOCK_TITLES[block]}: {total} runs", flush=True,
                  file=self.stream)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def run(args: argparse.Namespace) -> int:
    """Run the cross-validation, print it with the verdicts; return the exit status.

    Raises:
        ParameterError: for a bad robot or controller option.
    """
    from snakemj.files import dumps
    from snakemj.study.validate import COULOMB_RUNS, VISCOUS_RUNS

    robot, controller = robot_from(args), controller_from(args)
    evaluator = evaluator_from(args)
    progress = Progress()
    blocks, verdicts = {}, []
    try:
        for name, block, runs in (("viscous", _viscous, VISCOUS_RUNS),
                                  ("coulomb", _coulomb, COULOMB_RUNS)):
            if args.only in (None, name):
                progress.start(name, runs)
                data, verdict = block(robot, controller, args, progress, evaluator)
                progress.close()
                if not args.json:
                    print(verdict.line(), flush=True)
                blocks[name] = {**data, "verdict": verdict.as_dict()}
                verdicts.append(verdict)
    finally:
        progress.close()
        evaluator.close()
    passed = all(v.passed for v in verdicts)
    if args.json:
        print(dumps({**blocks, "passed": passed}))
    return EXIT_OK if passed else EXIT_CHECK_FAILED


def _viscous(robot, controller, args: argparse.Namespace, progress: Progress, evaluator):
    from snakemj.study.validate import cross_validation, format_table, worst_case
    from snakemj.study.verdict import viscous_verdict

    rows = cross_validation(robot, controller=controller, nthread=args.threads,
                            progress=progress, evaluator=evaluator)
    progress.close()
    if not args.json:
        print(format_table(rows))
        for label in ("mujoco-viscous", "mujoco-contact", "kinematic"):
            w = worst_case(rows, label, "analytic")
            print(f"worst |relative difference| {label} vs analytic over {w['rows']} moving "
                  f"gaits: power {w['power']:.2e}, speed {w['speed']:.2e}")
    return {"rows": [r.as_dict() for r in rows]}, viscous_verdict(rows)


def _print_left_out(rows) -> None:
    """MuJoCo against the steady perfect-tracking orbit on the rows left out as not steady."""
    from snakemj.study.validate import STEADY_CYCLES, worst_case

    left = [r for r in rows if abs(r.speed["analytic"]) > 0.01
            and not r.steady("mujoco-coulomb", "analytic")]
    if not left:
        return
    w = worst_case(left, "mujoco-coulomb", "kinematic-steady", min_speed=0.01)
    unsteady = f" ({w['unsteady']} still not steady)" if w["unsteady"] else ""
    print(f"worst |relative difference| mujoco-coulomb vs kinematic run to its steady state "
          f"(up to {STEADY_CYCLES:g} cycles) over the {len(left)} gaits left out above"
          f"{unsteady}: power {w['power']:.2e}, speed {w['speed']:.2e}")


def _coulomb(robot, controller, args: argparse.Namespace, progress: Progress, evaluator):
    import dataclasses

    from snakemj.params import FRICTION_CASES, Gait
    from snakemj.study.validate import (
        COULOMB_RUNS,
        coulomb_validation,
        normal_forces,
        regularisation_study,
    )
    from snakemj.study.verdict import coulomb_verdict

    rows = coulomb_validation(robot, controller=controller, nthread=args.threads,
                              progress=progress, evaluator=evaluator)
    gait = Gait.from_degrees(30.0, 60.0, 2.0)
    forces = []
    for f in FRICTION_CASES:
        forces.append(normal_forces(gait, dataclasses.replace(robot, friction=f)))
        progress("coulomb", 1, COULOMB_RUNS)
    scales = regularisation_study(robot, gait=gait)
    progress("coulomb", len(FRICTION_CASES), COULOMB_RUNS)
    progress.close()
    if not args.json:
        _print_coulomb(robot, rows, forces, scales)
    return ({"rows": [r.as_dict() for r in rows],
             "normal_forces": [dataclasses.asdict(nf) for nf in forces],
             "regularisation": scales}, coulomb_verdict(rows, forces))


def _print_coulomb(robot, rows, forces, scales) -> None:
    from snakemj.study.validate import format_coulomb_table, worst_case

    print(f"\nCoulomb coulomb ground (mu_t = {robot.mu_t:g}, mu_n = {robot.mu_n:g}):\n")
    print(format_coulomb_table(rows))
    for label in ("mujoco-coulomb", "kinematic"):
        w = worst_case(rows, label, "analytic", min_speed=0.01)
        left = (f" ({w['unsteady']} not steady left out, the largest there: power "
                f"{w['unsteady_power']:.2e}, speed {w['unsteady_speed']:.2e})"
                if w["unsteady"] else "")
        print(f"worst |relative difference| {label} vs analytic over {w['rows']} moving "
              f"steady gaits{left}: power {w['power']:.2e}, speed {w['speed']:.2e}")
    _print_left_out(rows)
    for nf in forces:
        print(f"normal force per link / m g ({nf.friction}, alpha 30 beta 60 omega 2): "
              f"mean {min(nf.mean):.4f}-{max(nf.mean):.4f}, instantaneous "
              f"{nf.low:.4f}-{nf.high:.4f}, total {nf.total:.6f}")
    for s in scales:
        change = ("" if s["d_power"] is None else
                  f" (from the previous scale: power {s['d_power']:+.1e}, speed "
                  f"{s['d_speed']:+.1e})")
        print(f"regularisation {s['friction']}: v_reg {s['v_reg']:g} m/s: power "
              f"{s['power']:.6g} W, speed {s['speed']:.6g} m/s{change}")
