"""``snakemj evaluate``: score one gait, or a CSV of gaits, by mean input power and speed.

One gait prints a short report (or one JSON object with ``--json``). A gait table
(``--gaits``) gives one CSV row per input row; ``--out`` is checked before any gait is
computed, and if writing it still fails the rows go to a fallback file that the error names.
Exit status 1 when a gait diverged, 2 when a row was refused (the other rows are computed
and written all the same).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

from snakemj.cli import (
    EXIT_BAD_INPUT,
    EXIT_FAILED_GAITS,
    EXIT_OK,
    HelpFormatter,
    require_extra,
)
from snakemj.cli.options import (
    add_controller_options,
    add_family_options,
    add_gait_options,
    add_robot_options,
    add_threads_option,
    controller_from,
    family_params_from,
    gait_from,
    robot_from,
)
from snakemj.engine.distributed import SCHEDULER_ENV, scheduler_address
from snakemj.engine.evaluate import BACKENDS, evaluate, label_family
from snakemj.engine.evaluation import FIELD_COLUMNS, Evaluation
from snakemj.engine.setup import Setup
from snakemj.files import OutputError, check_output_path, dumps
from snakemj.model.mjcf import GROUNDS
from snakemj.output.tables import (
    output_columns,
    read_family_table,
    read_gait_table,
    result_rows,
    write_rows,
)
from snakemj.params import Controller, ParameterError, Robot
from snakemj.physics.families import GaitFamily
from snakemj.physics.families import family as gait_family


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    """Register the ``evaluate`` sub-command."""
    p = subparsers.add_parser(
        "evaluate", formatter_class=HelpFormatter,
        help="score gaits by mean input power and forward speed",
        description=__doc__.split("\n\n", 1)[1],
    )
    add_gait_options(p, required=False)
    p.add_argument("--gaits", metavar="FILE.csv",
                   help="many gaits: a CSV with columns alpha_deg,beta_deg,omega_rad_s (or "
                        "alpha,beta,omega; with --family, the family's columns); any result "
                        "or front file of snakemj works")
    add_family_options(p)
    p.add_argument("--out", type=Path, metavar="RESULTS.csv",
                   help="with --gaits: write the results here (default: stdout)")
    p.add_argument("--backend", choices=BACKENDS, default="mujoco",
                   help="mujoco (closed loop), analytic (eq. 4, PD loop) or kinematic "
                        "(eq. 4, joints prescribed)")
    p.add_argument("--ground", choices=GROUNDS, default="contact",
                   help="ground model: contact or viscous (the viscous law; they differ for "
                        "the mujoco backend only) or coulomb (Coulomb friction, every backend)")
    p.add_argument("--json", action="store_true", help="one gait: print one JSON object")
    p.add_argument("--step-control", action=argparse.BooleanOptionalAction, default=None,
                   help="mujoco backend, coulomb ground: evaluate again, at smaller steps, the "
                        "gaits whose energy balance (power / dissipated - 1, their step error) "
                        "misses the 5e-4 power target (default: on there; --no-step-control "
                        "keeps every gait at its planned step)")
    add_threads_option(p)
    p.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                   help=f"send the batches to a Dask scheduler (or set {SCHEDULER_ENV}); "
                        "needs snakemj[dask]")
    add_robot_options(p)
    add_controller_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Evaluate as asked and write the results; return the exit status.

    Raises:
        ParameterError: for a bad option, gait or output path.
        OutputError: if the results could not be written (the message says where they are).
    """
    fam = None if args.family == "serpenoid" else gait_family(args.family, n_links=args.links)
    if args.param and fam is None:
        raise ParameterError("--param sets a parameter of a --family other than the serpenoid")
    if args.gaits is not None:
        if any(v is not None for v in (args.alpha, args.beta, args.omega)) or args.param:
            raise ParameterError("give either --gaits FILE or --alpha/--beta/--omega, not both")
        return _run_table(args, fam)
    missing = [f"--{n}" for n in ("alpha", "beta", "omega") if getattr(args, n) is None]
    if missing:
        raise ParameterError(f"missing {', '.join(missing)} (or give --gaits FILE.csv)")
    if args.out is not None:
        raise ParameterError("--out goes with --gaits")
    gait = gait_from(args) if fam is None else family_params_from(args, fam)
    result = _evaluate(gait, args, robot_from(args), controller_from(args), fam=fam)
    rec = gait_record(result, 0, echo=(args.alpha, args.beta, args.omega))
    if args.json:
        print(dumps(rec))
    else:
        _print_report(rec, args)
    return EXIT_FAILED_GAITS if rec["status"] == "unstable" else EXIT_OK


def gait_record(result: Evaluation, i: int, *, echo: tuple[float, float, float]) -> dict:
    """Gait ``i`` as a flat dict in the table vocabulary, with the kernel form and settings.

    Args:
        echo: the gait as the user gave it (deg, deg, rad/s), reported as given.
    """
    from snakemj.physics import native

    rec = result.record(i)
    out = dict(zip(("alpha_deg", "beta_deg", "omega_rad_s"), echo, strict=True))
    if result.params is not None:  # a family's gait: its parameters, as evaluated
        out = {"family": result.family, **{c: rec[c] for c in result.param_columns}}
    out.update({column: rec[field] for field, column in FIELD_COLUMNS.items()})
    out.update(steady=rec["steady"], status=rec["status"], backend=rec["backend"],
               ground=rec["ground"], kernel=native.kernel_form())
    return out


def _evaluate(gaits, args: argparse.Namespace, robot: Robot, controller: Controller,
              progress: Callable[[int], None] | None = None, *,
              fam: GaitFamily | None = None) -> Evaluation:
    options = dict(backend=args.backend, ground=args.ground, controller=controller)
    address = scheduler_address(args.scheduler)
    if address is not None:
        require_extra("distributed", "dask", "--scheduler")
        from snakemj.engine.distributed import evaluate_distributed

        waves = gaits if fam is None else fam.waveforms(gaits, robot.n_links)
        result = evaluate_distributed(waves, robot, scheduler=address, progress=progress,
                                      step_control=args.step_control, **options)
        return label_family(result, fam, None if fam is None else fam.check(gaits))
    return evaluate(gaits, robot, nthread=args.threads, progress=progress,
                    step_control=args.step_control, family=fam, **options)


def _run_table(args: argparse.Namespace, fam: GaitFamily | None) -> int:
    from tqdm import tqdm

    robot, controller = robot_from(args), controller_from(args)
    if args.out is not None:
        check_output_path(args.out)
    table = read_gait_table(args.gaits) if fam is None else read_family_table(args.gaits, fam)
    for line, reason in table.errors.items():
        print(f"{args.gaits}:{line}: skipped: {reason}", file=sys.stderr)
    result = None
    if len(table.gaits):
        with tqdm(total=len(table.gaits), unit="gait", file=sys.stderr, disable=None,
                  desc="evaluate") as bar:
            result = _evaluate(table.gaits, args, robot, controller, progress=bar.update,
                               fam=fam)
    rows = result_rows(table, result)
    _write_or_keep(rows, args.out, output_columns(result, fam))
    failed = 0 if result is None else int((result.status == "unstable").sum())
    print(f"{len(table.gaits)} gaits evaluated, {failed} unstable, {len(table.errors)} rows "
          f"refused" + (f"; results in {args.out}" if args.out else ""), file=sys.stderr)
    if table.errors:
        return EXIT_BAD_INPUT
    return EXIT_FAILED_GAITS if failed else EXIT_OK


def _write_or_keep(rows: list[dict], out: Path | None, columns: tuple[str, ...]) -> None:
    """Write the rows to ``out`` (or stdout); if that fails, keep them in a fallback file.

    Raises:
        OutputError: naming what failed and where the rows are.
    """
    try:
        write_rows(rows, out, stream=sys.stdout, columns=columns)
        return
    except OSError as exc:
        reason = exc.strerror or str(exc)
    try:
        fd, kept = tempfile.mkstemp(prefix="snakemj-results-", suffix=".csv")
        os.close(fd)
        write_rows(rows, kept, columns=columns)
    except OSError as exc:
        raise OutputError(f"cannot write {out} ({reason}), nor a copy in the temporary folder "
                          f"({exc.strerror or exc}); the results are lost") from None
    raise OutputError(f"cannot write {out} ({reason}); the results are kept in {kept}; "
                      "copy it, or free space and run again")


def _print_report(rec: dict, args: argparse.Namespace) -> None:
    scene = Setup(backend=args.backend, ground=args.ground).backend_class.simulates_scene
    ground = f", {args.ground} ground" if scene else ""
    if "family" in rec:
        values = ", ".join(f"{k} {v:g}" for k, v in rec.items()
                           if k not in ("family",) and k in _family_columns(args))
        print(f"gait        {rec['family']}: {values} ({args.friction}, {args.backend}{ground})")
    else:
        print(f"gait        alpha {rec['alpha_deg']:g} deg, beta {rec['beta_deg']:g} deg, "
              f"omega {rec['omega_rad_s']:g} rad/s ({args.friction}, {args.backend}{ground})")
    if rec["status"] == "unstable":
        print("status      unstable: the simulation diverged; no numbers")
        return
    print(f"power       {rec['power_W']:.6g} W")
    print(f"speed       {rec['speed_m_s']:.6g} m/s")
    if rec["lateral_speed_m_s"] is not None:
        print(f"lateral     {rec['lateral_speed_m_s']:.3g} m/s, heading drift "
              f"{rec['heading_rate_rad_s']:.3g} rad/s, travel "
              f"{math.degrees(rec['drift_angle_rad']):.2f} deg off the mean heading")
    if rec["mirror_error"] is not None:
        print(f"mirror      {rec['mirror_error']:.3g} of the speed (half-cycle window; lateral "
              "speed and heading drift vanish on its mirror-symmetric orbit)")
    print(f"tracking    max |phi - phi_r| {math.degrees(rec['max_tracking_error_rad']):.3g} deg")
    print(f"status      {rec['status']} after {rec['cycles']:g} measured cycles")


def _family_columns(args: argparse.Namespace) -> tuple[str, ...]:
    return gait_family(args.family, n_links=args.links).columns
