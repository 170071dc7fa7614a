"""``snakemj validate``: cross-validate the MuJoCo, analytic and kinematic backends.

Eight gaits over the report's bounds, both friction cases, every backend: first on the
report's viscous law (MuJoCo's contact and viscous grounds against eq. 4), then on the dry
coulomb ground (MuJoCo's contacts against the analytic dry-friction model), with the normal
forces against m g per link and the analytic model's convergence as its regularisation
velocity shrinks. Prints Markdown tables and the worst relative differences, or the rows as
strict JSON (``null`` where a value is undefined). The dry block takes several minutes.
"""

from __future__ import annotations

import argparse

from snakemj.cli import EXIT_OK, HelpFormatter
from snakemj.cli.options import (
    add_controller_options,
    add_robot_options,
    add_threads_option,
    controller_from,
    robot_from,
)


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register the ``validate`` sub-command."""
    p = subparsers.add_parser(
        "validate", formatter_class=HelpFormatter,
        help="cross-validate the MuJoCo, analytic and kinematic backends",
        description=__doc__.split("\n\n", 1)[1],
    )
    p.add_argument("--json", action="store_true", help="print the rows as JSON")
    p.add_argument("--only", choices=("viscous", "coulomb"), default=None,
                   help="run one block: the viscous law or the dry coulomb ground")
    add_threads_option(p)
    add_robot_options(p, friction=False)
    add_controller_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the cross-validation and print it; return the exit status.

    Raises:
        ParameterError: for a bad robot or controller option.
    """
    from snakemj.files import dumps

    robot, controller = robot_from(args), controller_from(args)
    blocks = {}
    if args.only in (None, "viscous"):
        blocks["viscous"] = _viscous(robot, controller, args)
    if args.only in (None, "coulomb"):
        blocks["coulomb"] = _coulomb(robot, controller, args)
    if args.json:
        print(dumps(blocks if args.only is None else blocks[args.only]))
    return EXIT_OK


def _viscous(robot, controller, args: argparse.Namespace) -> list[dict]:
    from snakemj.study.validate import cross_validation, format_table, worst_case

    rows = cross_validation(robot, controller=controller, nthread=args.threads)
    if not args.json:
        print(format_table(rows))
        for label in ("mujoco-viscous", "mujoco-contact", "kinematic"):
            w = worst_case(rows, label, "analytic")
            print(f"worst |relative difference| {label} vs analytic over {w['rows']} moving "
                  f"gaits: power {w['power']:.2e}, speed {w['speed']:.2e}")
    return [r.as_dict() for r in rows]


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


def _coulomb(robot, controller, args: argparse.Namespace) -> dict:
    import dataclasses

    from snakemj.params import FRICTION_CASES, Gait
    from snakemj.study.validate import (
        coulomb_validation,
        format_coulomb_table,
        normal_forces,
        regularisation_study,
        worst_case,
    )

    rows = coulomb_validation(robot, controller=controller, nthread=args.threads)
    gait = Gait.from_degrees(30.0, 60.0, 2.0)
    forces = [normal_forces(gait, dataclasses.replace(robot, friction=f)) for f in FRICTION_CASES]
    scales = regularisation_study(robot, gait=gait)
    if not args.json:
        print(f"\nDry coulomb ground (mu_t = {robot.mu_t:g}, mu_n = {robot.mu_n:g}):\n")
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
    return {"rows": [r.as_dict() for r in rows],
            "normal_forces": [dataclasses.asdict(nf) for nf in forces],
            "regularisation": scales}
