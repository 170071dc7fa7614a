"""Argument types and the option groups shared by the sub-commands, each defined once.

Every command that simulates takes the same robot options (:func:`add_robot_options`);
those that run the PD loop also take the controller gains (:func:`add_controller_options`),
and those that draw or search on MuJoCo the ground (:func:`add_ground_option`). Defaults are
the library's own (:class:`~snakemj.params.Robot`, :class:`~snakemj.params.Controller`:
gains left out follow the robot), so a command run with default options computes exactly
what the library computes with default arguments.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from snakemj.params import (
    FRICTION_CASES,
    Controller,
    Gait,
    ParameterError,
    Robot,
    SearchSpace,
)

_ROBOT = Robot()
_CONTROLLER = Controller()
_SPACE = SearchSpace()


def finite_number(text: str) -> float:
    """argparse type: a finite float, else a usage error naming the text."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"not a finite number: {text!r}")
    return value


def positive_int(text: str) -> int:
    """argparse type: an integer >= 1, else a usage error naming the text."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def add_gait_options(p: argparse.ArgumentParser, *, required: bool) -> None:
    """``--alpha``, ``--beta``, ``--omega`` (deg, deg, rad/s), within the report's bounds."""
    s = _SPACE
    p.add_argument("--alpha", type=finite_number, required=required, metavar="DEG",
                   help=f"amplitude, deg ({s.alpha_deg[0]:g}-{s.alpha_deg[1]:g})")
    p.add_argument("--beta", type=finite_number, required=required, metavar="DEG",
                   help=f"phase lag, deg ({s.beta_deg[0]:g}-{s.beta_deg[1]:g})")
    p.add_argument("--omega", type=finite_number, required=required, metavar="RAD_S",
                   help=f"frequency, rad/s ({s.omega[0]:g}-{s.omega[1]:g})")


def gait_from(args: argparse.Namespace) -> Gait:
    """The gait of ``--alpha/--beta/--omega``.

    Raises:
        ParameterError: for a gait outside the search space (eq. 24).
    """
    gait = Gait.from_degrees(args.alpha, args.beta, args.omega)
    _SPACE.check(gait)
    return gait


def add_family_options(p: argparse.ArgumentParser) -> None:
    """``--family NAME`` and ``--param COLUMN=VALUE`` (repeatable) for gaits of other families."""
    from snakemj.physics.families import FAMILIES

    p.add_argument("--family", choices=FAMILIES, default="serpenoid",
                   help="gait family (docs/families.md); one gait of it is the serpenoid of "
                        "--alpha/--beta/--omega changed by --param, many gaits a --gaits "
                        "table with the family's columns")
    p.add_argument("--param", action="append", default=[], metavar="COLUMN=VALUE",
                   help="with --family: set one parameter of the gait in its column's unit, "
                        "e.g. --param s3_deg=10 --param c3_deg=5, or taper=0.5")


def family_params_from(args: argparse.Namespace, fam) -> np.ndarray:
    """The (1, P) parameters of ``--alpha/--beta/--omega`` in ``fam``, with ``--param`` applied.

    Raises:
        ParameterError: for an unknown column, a value that is not a number, or a gait
            outside the family's bounds.
    """
    from snakemj.output.tables import check_bounds

    gait = gait_from(args)
    n = fam.n_var
    params = fam.from_serpenoid(gait.as_array()[None, :], args.links)[0]
    scale = fam.to_degrees(np.ones(n))
    for item in args.param:
        name, _, text = item.partition("=")
        if name.strip() not in fam.columns:
            raise ParameterError(f"--param {item}: a {fam.name} gait's columns are "
                                 f"{', '.join(fam.columns)}")
        try:
            value = float(text)
        except ValueError:
            raise ParameterError(f"--param {item}: the value must be a number") from None
        if not math.isfinite(value):
            raise ParameterError(f"--param {item}: the value must be finite")
        i = fam.columns.index(name.strip())
        params[i] = value / scale[i]
    check_bounds(fam, params)
    return params[None, :]


def add_threads_option(p: argparse.ArgumentParser) -> None:
    """``--threads N`` (>= 1; default all cores)."""
    p.add_argument("--threads", type=positive_int, default=None,
                   help="MuJoCo threads, and reproduce's worker processes, >= 1 (default: all "
                        "cores; 1 keeps all the work on one core); results do not depend on it")


def add_robot_options(p: argparse.ArgumentParser, *, friction: bool = True) -> None:
    """The robot's parameters; ``--friction`` too unless the command runs both cases."""
    g = p.add_argument_group("robot")
    if friction:
        g.add_argument("--friction", choices=FRICTION_CASES, default=_ROBOT.friction,
                       help="sliding (eq. 5 torque) or rolling (wheels, no torque)")
    g.add_argument("--links", type=int, default=_ROBOT.n_links, metavar="N",
                   help="number of links n, >= 2")
    g.add_argument("--ct", type=finite_number, default=_ROBOT.c_t,
                   help="tangential friction c_t per link, N s/m, > 0")
    g.add_argument("--cn", type=finite_number, default=_ROBOT.c_n,
                   help="normal friction c_n per link, N s/m, > 0")
    g.add_argument("--mass", type=finite_number, default=_ROBOT.mass, help="link mass m, kg, > 0")
    g.add_argument("--half-length", type=finite_number, default=_ROBOT.half_length,
                   help="link half-length l, m, > 0")
    g.add_argument("--radius", type=finite_number, default=None, metavar="M",
                   help="link capsule radius, m, > 0, for drawing and contact geometry "
                        "(default: l / 20, 0.05 m for l = 1 m)")
    g.add_argument("--mu-t", type=finite_number, default=_ROBOT.mu_t,
                   help="Coulomb friction coefficient along the link (--ground coulomb only), > 0; "
                        "as measured for snakes sliding forward on cloth (Hu et al., PNAS 2009)")
    g.add_argument("--mu-n", type=finite_number, default=_ROBOT.mu_n,
                   help="Coulomb friction coefficient across the link (--ground coulomb only), > 0; "
                        "as measured for snakes sliding sideways on cloth (Hu et al., PNAS 2009)")


def robot_from(args: argparse.Namespace) -> Robot:
    """The :class:`Robot` of the parsed robot options.

    Raises:
        ParameterError: for a value the robot refuses, or zero friction (viscous or Coulomb).
    """
    # The library accepts zero friction (invariant tests); a user asking for it is a mistake.
    for name, value in (("c_t", args.ct), ("c_n", args.cn)):
        if value <= 0:
            raise ParameterError(f"{name} must be > 0, got {value:g}")
    return Robot(n_links=args.links, mass=args.mass, half_length=args.half_length,
                 c_t=args.ct, c_n=args.cn, radius=getattr(args, "radius", None),
                 friction=getattr(args, "friction", _ROBOT.friction),
                 mu_t=args.mu_t, mu_n=args.mu_n)


def add_controller_options(p: argparse.ArgumentParser) -> None:
    """The joint PD gains of the MuJoCo and analytic closed loop (default: fitted to the robot)."""
    g = p.add_argument_group("controller")
    g.add_argument("--kp", type=finite_number, default=None,
                   help=f"joint stiffness Kp, N m/rad, > 0 (default: fitted to the robot, "
                        f"{_CONTROLLER.kp:g} * m l^2 / (1 kg m^2): {_CONTROLLER.kp:g} for the "
                        f"default robot)")
    g.add_argument("--kd", type=finite_number, default=None,
                   help=f"joint damping Kd, N m s/rad, >= 0 (default: fitted to the robot, "
                        f"{_CONTROLLER.kd:g} * m l^2 / (1 kg m^2))")


def controller_from(args: argparse.Namespace) -> Controller:
    """The :class:`Controller` of ``--kp/--kd`` (a gain left out follows the robot).

    Raises:
        ParameterError: for Kp <= 0 (the joints would not follow the gait) or Kd < 0.
    """
    if args.kp is not None and args.kp <= 0:
        raise ParameterError(f"kp must be > 0, got {args.kp:g}")
    return Controller(kp=args.kp, kd=args.kd)


def add_ground_option(p: argparse.ArgumentParser) -> None:
    """``--ground``: MuJoCo's ground model (contact, viscous or coulomb)."""
    from snakemj.model.mjcf import GROUNDS

    p.add_argument("--ground", choices=GROUNDS, default="contact",
                   help="ground model: contact or viscous (the viscous law; they differ on "
                        "MuJoCo only) or coulomb (Coulomb friction)")
