"""Command line: ``snakemj evaluate | validate``.

The command line only parses arguments, calls the library and writes its
results; user errors become one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
from typing import Sequence

from tqdm import tqdm

from snakemj.commands import PLUGINS, finite_number
from snakemj.distributed import SCHEDULER_ENV, scheduler_address
from snakemj.evaluate import BACKENDS, evaluate
from snakemj.mjcf_model import GROUNDS
from snakemj.params import FRICTION_CASES, Gait, ParameterError, Robot, SearchSpace
from snakemj.tables import read_gait_table, result_rows, write_rows


def _add_robot_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--friction", choices=FRICTION_CASES, default="sliding")
    p.add_argument("--links", type=int, default=6, help="number of links n (>= 2)")
    p.add_argument("--ct", type=finite_number, default=0.1, help="tangential friction c_t, N s/m")
    p.add_argument("--cn", type=finite_number, default=10.0, help="normal friction c_n, N s/m")
    p.add_argument("--mass", type=finite_number, default=1.0, help="link mass m, kg")
    p.add_argument("--half-length", type=finite_number, default=1.0, help="link half-length l, m")


def _robot(args: argparse.Namespace) -> Robot:
    # The library accepts zero friction (invariant tests); a user asking for it is a mistake.
    for name, value in (("c_t", args.ct), ("c_n", args.cn)):
        if value <= 0:
            raise ParameterError(f"{name} must be > 0, got {value:g}")
    return Robot(n_links=args.links, mass=args.mass, half_length=args.half_length,
                 c_t=args.ct, c_n=args.cn, friction=args.friction)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="snakemj", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    ev = sub.add_parser("evaluate", help="score gaits by mean input power and forward speed")
    ev.add_argument("--alpha", type=finite_number, help="amplitude, deg (3-90)")
    ev.add_argument("--beta", type=finite_number, help="phase lag, deg (6-180)")
    ev.add_argument("--omega", type=finite_number, help="frequency, rad/s (0.5-5)")
    ev.add_argument("--gaits", metavar="FILE.csv",
                    help="many gaits: a CSV with columns alpha,beta,omega (deg, deg, rad/s)")
    ev.add_argument("--out", metavar="RESULTS.csv", help="with --gaits: write here, not stdout")
    ev.add_argument("--threads", type=int, default=None,
                    help="threads (default: all cores; 1 keeps all the work on one core)")
    ev.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                    help=f"send the batches to a Dask scheduler (or set {SCHEDULER_ENV})")
    ev.add_argument("--backend", choices=BACKENDS, default="mujoco")
    ev.add_argument("--ground", choices=GROUNDS, default="contact")
    ev.add_argument("--json", action="store_true", help="print one JSON object")
    _add_robot_options(ev)

    va = sub.add_parser("validate", help="cross-validate MuJoCo, analytic and kinematic backends")
    va.add_argument("--json", action="store_true", help="print the rows as JSON")
    ev.set_defaults(func=_cmd_evaluate)
    va.set_defaults(func=_cmd_validate)
    for name in PLUGINS:
        try:
            module = importlib.import_module(f"snakemj.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"snakemj.commands.{name}":
                raise
            continue
        module.add_parser(sub)
    return parser


def _run(gaits, robot: Robot, args: argparse.Namespace, progress=None):
    options = dict(backend=args.backend, ground=args.ground)
    address = scheduler_address(args.scheduler)
    if address is not None:
        from snakemj.distributed import evaluate_distributed

        return evaluate_distributed(gaits, robot, scheduler=address, progress=progress, **options)
    if args.threads is not None and args.threads < 1:
        raise ParameterError(f"--threads must be >= 1, got {args.threads}")
    return evaluate(gaits, robot, nthread=args.threads, progress=progress, **options)


def _cmd_evaluate_table(args: argparse.Namespace) -> int:
    table = read_gait_table(args.gaits)
    for line, reason in table.errors.items():
        print(f"{args.gaits}:{line}: skipped: {reason}", file=sys.stderr)
    robot = _robot(args)
    result = None
    if len(table.gaits):
        with tqdm(total=len(table.gaits), unit="gait", file=sys.stderr, disable=None,
                  desc="evaluate") as bar:
            result = _run(table.gaits, robot, args, progress=bar.update)
    write_rows(result_rows(table, result), args.out, stream=sys.stdout)
    failed = 0 if result is None else int((result.status == "unstable").sum())
    print(f"{len(table.gaits)} gaits evaluated, {failed} unstable, {len(table.errors)} rows "
          f"refused" + (f"; results in {args.out}" if args.out else ""), file=sys.stderr)
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    if args.gaits is not None:
        if any(v is not None for v in (args.alpha, args.beta, args.omega)):
            raise ParameterError("give either --gaits FILE or --alpha/--beta/--omega, not both")
        return _cmd_evaluate_table(args)
    missing = [f"--{n}" for n in ("alpha", "beta", "omega") if getattr(args, n) is None]
    if missing:
        raise ParameterError(f"missing {', '.join(missing)} (or give --gaits FILE.csv)")
    if args.out is not None:
        raise ParameterError("--out goes with --gaits")
    gait = Gait.from_degrees(args.alpha, args.beta, args.omega)
    SearchSpace().check(gait)
    result = _run(gait, _robot(args), args)
    rec = result.record(0)
    if args.json:
        print(json.dumps(rec))
    else:
        print(
            f"gait        alpha {rec['alpha_deg']:g} deg, beta {rec['beta_deg']:g} deg, "
            f"omega {rec['omega']:g} rad/s ({args.friction}, {args.backend}"
            + (f", {args.ground} ground)" if args.backend == "mujoco" else ")")
        )
        if rec["status"] == "unstable":
            print("status      unstable: the simulation diverged; no numbers")
            return 1
        print(f"power       {rec['power']:.6g} W")
        print(f"speed       {rec['speed']:.6g} m/s")
        if rec["lateral_speed"] is not None:
            print(f"lateral     {rec['lateral_speed']:.3g} m/s, heading drift "
                  f"{rec['heading_rate']:.3g} rad/s, travel "
                  f"{math.degrees(rec['drift_angle']):.2f} deg off the mean heading")
        if rec["mirror_error"] is not None:
            print(f"mirror      {rec['mirror_error']:.3g} of the speed (half-cycle window; lateral "
                  "speed and heading drift vanish on its mirror-symmetric orbit)")
        print(f"tracking    max |phi - phi_r| {math.degrees(rec['max_tracking_error']):.3g} deg")
        print(f"status      {rec['status']} after {rec['cycles']:g} measured cycles")
    return 0 if rec["status"] != "unstable" else 1


def _cmd_validate(args: argparse.Namespace) -> int:
    from snakemj.validate import cross_validation, format_table, worst_case

    rows = cross_validation()
    if args.json:
        print(json.dumps([r.__dict__ for r in rows]))
        return 0
    print(format_table(rows))
    for a in ("mujoco-viscous", "mujoco-contact", "kinematic"):
        w = worst_case(rows, a, "analytic")
        print(f"worst |relative difference| {a} vs analytic over {w['rows']} moving gaits: "
              f"power {w['power']:.2e}, speed {w['speed']:.2e}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``snakemj`` console script."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except ParameterError as exc:
        print(f"snakemj: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
