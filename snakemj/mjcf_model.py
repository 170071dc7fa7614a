"""MJCF model of the n-link snake, built with dm_control's PyMJCF.

The fixed part of the scene is ``models/snake_base.xml``; :func:`build_mjcf`
adds, in a loop, the links (capsules with an explicit inertia J = m l^2/3), a
planar root (slide x, slide y, hinge z on link 0), hinge joints at the link
ends, the joint actuators, one of two ground models, and sensors.

Joint actuators (two per joint, both ``dyntype="integrator"``):

* ``kp_j``: its activation *is* the reference phi_r (ctrl = slope of phi_r over
  the step), force = kp (act - phi);
* ``kd_j``: its activation is the reference velocity phi_r' (ctrl = slope of
  phi_r'), force = kd (act - phi').

Both references are continuous, piecewise linear and exact at every step, so
the stiff PD torque has no sample-and-hold jumps: with a held ctrl the kd term
jumps by kd phi_r'' dt each step and the power read at the steps was biased
by 2e-3 at omega = 5 rad/s (measured).

Together u = kp (phi_r - phi) + kd (phi_r' - phi') on each hinge, MuJoCo's sign
convention (positive work on phi).

Ground models (``ground=``):

* ``viscous``: the exact law of eq. 18-19 (and eq. 5 when sliding) as affine
  site actuators at each link centre: force = -c (site velocity along the gear
  direction, in the link frame). No Python callback, so ``mujoco.rollout`` can run it.
* ``contact``: a ground plane and one explicit ``<pair>`` per link whose soft
  contact friction acts as the viscous law (see :mod:`snakemj.contact_law`).
"""

from __future__ import annotations

import dataclasses
import math
import pathlib

import mujoco
import numpy as np
from dm_control import mjcf

from snakemj.params import Controller, ParameterError, Robot

GROUNDS: tuple[str, ...] = ("contact", "viscous")
MODELS_DIR = pathlib.Path(__file__).resolve().parent.parent / "models"
BASE_XML = MODELS_DIR / "snake_base.xml"


@dataclasses.dataclass(frozen=True)
class ContactLaw:
    """Soft-contact settings that turn MuJoCo contact friction into a viscous law.

    With no gravity and no vertical degree of freedom, each contact has a fixed
    penetration and a constant normal force; the friction cone is made so wide
    that it never binds, and the friction rows then obey
    f = -(A + R)^-1 (a0 + b v) ~= -(b / R) v - (1/R) a: a viscous force with
    coefficient b/R plus an "added mass" 1/R that is negligible when R is large
    (very soft impedance d). b is set per contact pair from MuJoCo's own
    regulariser R (read from ``efc_R`` after compiling) so that b/R = c exactly.
    """

    impedance: float = 1.0e-4  # solimp d (MuJoCo clamps it to >= 1e-4, mjMINIMP) (constant over the penetration), dimensionless
    impratio: float = 1.0e-3  # ratio of friction to normal impedance, dimensionless
    depth: float = 1.0e-3  # m, fixed penetration of the collision capsules
    mu_t: float = 1.0e4  # friction coefficient along the link (never binds)

    def __post_init__(self) -> None:
        for name in ("impedance", "impratio", "depth", "mu_t"):
            if not getattr(self, name) > 0:
                raise ParameterError(f"{name} must be > 0, got {getattr(self, name)!r}")


def check_ground(ground: str) -> str:
    """Return ``ground`` if it names a ground model.

    Raises:
        ParameterError: listing the allowed names.
    """
    if ground not in GROUNDS:
        raise ParameterError(f"ground must be one of {', '.join(GROUNDS)}, got {ground!r}")
    return ground


def contact_points(robot: Robot) -> float:
    """Half-distance, m, between the two contacts of a link's collision capsule.

    Two-point Gauss quadrature (+- l/sqrt(3)) makes two equal viscous contacts
    give the sliding case's rotational term c_n l^2/3 exactly (eq. 5); for
    rolling the contacts sit (almost) at the link centre, so that term vanishes
    (its residue, c_n (1e-6 l)^2, is below 1e-11 of the sliding value).
    """
    if robot.friction == "sliding":
        return robot.half_length / math.sqrt(3.0)
    return 1.0e-6 * robot.half_length


def build_mjcf(
    robot: Robot,
    *,
    ground: str = "contact",
    controller: Controller = Controller(),
    timestep: float = 2.0e-3,
    integrator: str = "RK4",
    law: ContactLaw = ContactLaw(),
    friction_damping: np.ndarray | None = None,
) -> mjcf.RootElement:
    """Build the scene as a PyMJCF tree.

    Args:
        robot: the robot parameters.
        ground: ``contact`` or ``viscous``.
        controller: joint PD gains.
        timestep: s. integrator: MuJoCo integrator name.
        law: soft-contact settings (``contact`` ground only).
        friction_damping: (n,) solreffriction damping b per link pair; ``None``
            puts 1 (use :func:`snakemj.contact_law.calibrated_mjcf` for the real values).

    Returns:
        The mjcf root element (call ``to_xml_string()`` or compile with
        :func:`compile_model`).

    Raises:
        ParameterError: for an unknown ground.
    """
    check_ground(ground)
    n, l, r = robot.n_links, robot.half_length, robot.radius
    root = mjcf.from_path(str(BASE_XML))
    root.model = f"snake{n}_{ground}_{robot.friction}"
    root.option.timestep = timestep
    root.option.integrator = integrator
    if ground == "contact":
        root.option.impratio = law.impratio
    z0 = r - law.depth if ground == "contact" else r
    inertia = robot.inertia
    parent = root.worldbody
    links = []
    half_gap = contact_points(robot)
    for i in range(n):
        pos = [0.0, 0.0, z0] if i == 0 else [2 * l, 0.0, 0.0]
        body = parent.add("body", name=f"link{i}", pos=pos, childclass="snake")
        if i == 0:
            body.add("joint", name="root_x", type="slide", axis=[1, 0, 0])
            body.add("joint", name="root_y", type="slide", axis=[0, 1, 0])
            body.add("joint", name="root_yaw", type="hinge", axis=[0, 0, 1])
        else:
            body.add("joint", name=f"joint{i - 1}", pos=[-l, 0, 0])
        # Explicit inertia: MuJoCo's own capsule inertia would be 0.357, not m l^2/3.
        body.add(
            "inertial",
            pos=[0, 0, 0],
            mass=robot.mass,
            diaginertia=[1e-3 * inertia, inertia, inertia],
        )
        body.add(
            "geom",
            name=f"link{i}_visual",
            fromto=[-l, 0, 0, l, 0, 0],
            size=[r],
            material="head" if i == n - 1 else "link",
        )
        body.add("site", name=f"link{i}_centre", pos=[0, 0, 0])
        if ground == "contact":
            body.add(
                "geom",
                name=f"link{i}_contact",
                dclass="contact",
                fromto=[-half_gap, 0, 0, half_gap, 0, 0],
                size=[r],
            )
        links.append(body)
        parent = body
    if ground == "contact":
        _add_contact_pairs(root, robot, law, friction_damping)
    else:
        _add_viscous_actuators(root, robot)
        # No contacts or constraints to solve: skipping that pipeline saves ~8 % per step.
        root.option.flag.constraint = "disable"
    _add_joint_actuators(root, robot, controller)
    _add_sensors(root, robot, ground)
    root.worldbody.add(
        "camera", name="track", mode="trackcom", pos=[0, -3.0 * n * l, 2.5 * n * l],
        xyaxes=[1, 0, 0, 0, 0.64, 0.77],
    )
    root.worldbody.add("camera", name="top", mode="trackcom", pos=[0, 0, 4.0 * n * l])
    return root


def _add_contact_pairs(root, robot: Robot, law: ContactLaw, damping: np.ndarray | None) -> None:
    n = robot.n_links
    ratio = math.sqrt(robot.c_n / robot.c_t) if robot.c_t > 0 else 1.0e3
    b = np.ones(n) if damping is None else np.asarray(damping, dtype=float)
    d = law.impedance
    for i in range(n):
        root.contact.add(
            "pair",
            name=f"ground{i}",
            geom1="floor",
            geom2=f"link{i}_contact",
            condim=3,
            friction=[law.mu_t, law.mu_t * ratio, 0.0, 0.0, 0.0],
            solimp=[d, d, 1.0, 0.5, 2.0],
            solref=[0.02, 1.0],
            # Negative solref = direct (stiffness, damping); MuJoCo divides the
            # damping by the impedance d, so b_given = b d.
            solreffriction=[-1.0e-9, -float(b[i]) * d],
            margin=0.0,
        )


def _add_viscous_actuators(root, robot: Robot) -> None:
    # force = biasprm[2] * actuator_velocity = -c * (site velocity along gear, link frame)
    terms = [("t", robot.c_t, [1, 0, 0, 0, 0, 0]), ("n", robot.c_n, [0, 1, 0, 0, 0, 0])]
    if robot.friction == "sliding":
        terms.append(("r", robot.c_rot, [0, 0, 0, 0, 0, 1]))
    for i in range(robot.n_links):
        for tag, c, gear in terms:
            root.actuator.add(
                "general",
                name=f"friction{i}_{tag}",
                site=f"link{i}_centre",
                gear=gear,
                gainprm=[0.0],
                biastype="affine",
                biasprm=[0.0, 0.0, -c],
                ctrllimited=False,
            )


def _add_joint_actuators(root, robot: Robot, controller: Controller) -> None:
    kp, kd = controller.kp, controller.kd
    for j in range(robot.n_links - 1):
        root.actuator.add(
            "general", name=f"kp{j}", joint=f"joint{j}", dyntype="integrator",
            gainprm=[kp], biastype="affine", biasprm=[0.0, -kp, 0.0], dclass="snake",
        )
        root.actuator.add(
            "general", name=f"kd{j}", joint=f"joint{j}", dyntype="integrator",
            gainprm=[kd], biastype="affine", biasprm=[0.0, 0.0, -kd], dclass="snake",
        )


def _add_sensors(root, robot: Robot, ground: str) -> None:
    s = root.sensor
    # Per-actuator forces: a jointactuatorfrc sensor would also pick up the
    # friction site actuators' generalised forces on the hinge.
    for j in range(robot.n_links - 1):
        s.add("actuatorfrc", name=f"kp_torque{j}", actuator=f"kp{j}")
        s.add("actuatorfrc", name=f"kd_torque{j}", actuator=f"kd{j}")
    for j in range(robot.n_links - 1):
        s.add("jointpos", name=f"phi{j}", joint=f"joint{j}")
    for j in range(robot.n_links - 1):
        s.add("jointvel", name=f"phi_dot{j}", joint=f"joint{j}")
    s.add("subtreecom", name="com", body="link0")
    s.add("subtreelinvel", name="com_vel", body="link0")
    s.add("jointpos", name="yaw", joint="root_yaw")
    s.add("jointvel", name="yaw_rate", joint="root_yaw")
    if ground == "viscous":
        for act in root.find_all("actuator"):
            if act.name.startswith("friction"):
                s.add("actuatorfrc", name=f"{act.name}_frc", actuator=act.name)
                s.add("actuatorvel", name=f"{act.name}_vel", actuator=act.name)


def compile_model(root: mjcf.RootElement) -> mujoco.MjModel:
    """Compile a PyMJCF tree into an MjModel (assets included)."""
    return mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())


def calibrate_friction_damping(robot: Robot, law: ContactLaw = ContactLaw(), **build) -> np.ndarray:
    """solreffriction damping b per link so that each contact's friction is -c v exactly.

    Compiles the scene with b = 1, reads MuJoCo's regulariser ``efc_R`` of the
    normal-to-link friction row of each contact (first tangent = link axis,
    second = link normal; their R differ by (mu_n/mu_t)^2 = c_n/c_t) and returns
    b_i = (c_n / 2) R_i for the two contacts of link i.

    Raises:
        RuntimeError: if the compiled model does not have two active contacts per link.
    """
    root = build_mjcf(robot, ground="contact", law=law, **build)
    model = compile_model(root)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    if data.ncon != 2 * robot.n_links:
        raise RuntimeError(f"expected {2 * robot.n_links} ground contacts, found {data.ncon}")
    b = np.zeros(robot.n_links)
    for c in data.contact[: data.ncon]:
        link = int(model.geom_bodyid[c.geom2]) - 1
        b[link] = 0.5 * robot.c_n * data.efc_R[c.efc_address + 2]
    return b


def scene(
    robot: Robot,
    *,
    ground: str = "contact",
    controller: Controller = Controller(),
    timestep: float = 2.0e-3,
    integrator: str = "RK4",
    law: ContactLaw = ContactLaw(),
) -> mjcf.RootElement:
    """The complete, calibrated scene for ``robot`` (the one entry point for consumers)."""
    build = dict(controller=controller, timestep=timestep, integrator=integrator)
    if ground == "contact":
        damping = calibrate_friction_damping(robot, law, **build)
        return build_mjcf(robot, ground=ground, law=law, friction_damping=damping, **build)
    return build_mjcf(robot, ground=ground, **build)


def default_model_path(robot: Robot, ground: str) -> pathlib.Path:
    """Where the committed default model for ``robot`` and ``ground`` lives."""
    return MODELS_DIR / f"snake{robot.n_links}_{ground}_{robot.friction}.xml"


def model_xml(robot: Robot, ground: str) -> str:
    """The calibrated scene as MJCF text, exactly as committed under ``models/``."""
    header = (
        f"<!-- Generated by snakemj.mjcf_model (scripts/export_models.py): n = {robot.n_links}, "
        f"ground = {ground}, friction = {robot.friction}.\n"
        "     View it with: python -m mujoco.viewer --mjcf=<this file> -->\n"
    )
    return header + scene(robot, ground=ground).to_xml_string()
