"""MJCF model of the n-link snake, built with dm_control's PyMJCF.

The fixed part of the scene is ``snakemj/model/xml/snake_base.xml`` (package data); :func:`build_mjcf`
adds, in a loop, the links (capsules with an explicit inertia J = m l^2/3), a
planar root (slide x, slide y, hinge z on link 0; on the ``coulomb`` ground also a
vertical slide, and one on every other link), hinge joints at the link ends, the joint
actuators, one of three ground models, and sensors.

Joint actuators (two per joint, both ``dyntype="integrator"``):

* ``kp_j``: its activation *is* the reference phi_r (ctrl = slope of phi_r over
  the step), force = kp (act - phi);
* ``kd_j``: its activation is the reference velocity phi_r' (ctrl = slope of
  phi_r'), force = kd (act - phi').

Both references are continuous, piecewise linear and exact at every step, so
the stiff PD torque has no sample-and-hold jumps: with a held ctrl the kd term
jumps by kd phi_r'' dt each step, which biases the power read at the steps at
high omega.

Together u = kp (phi_r - phi) + kd (phi_r' - phi') on each hinge, MuJoCo's sign
convention (positive work on phi).

Ground models (``ground=``):

* ``viscous``: the exact law of eq. 18-19 (and eq. 5 when sliding) as affine
  site actuators at each link centre: force = -c (site velocity along the gear
  direction, in the link frame). No Python callback, so ``mujoco.rollout`` can run it.
* ``contact``: a ground plane and one explicit ``<pair>`` (one contact) per link whose soft
  contact friction acts as the viscous law (see :class:`ContactLaw`, :func:`contact_geom`).
* ``coulomb``: gravity on, the chain resting on the plane through one contact per link,
  and real Coulomb friction: the elliptic cone with (mu_t, mu_n, mu_r) of the robot
  (:mod:`snakemj.model.coulomb`, :class:`~snakemj.model.coulomb.CoulombContact`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib.resources
import math
import os
import pathlib
from collections.abc import Iterator

import mujoco
import numpy as np


@contextlib.contextmanager
def _no_gl_probe() -> Iterator[None]:
    """Keep dm_control's import from probing an OpenGL back-end, leaving ``os.environ`` as it was.

    dm_control binds a renderer at import from ``MUJOCO_GL`` and, when it is unset, probes
    GLFW, which warns about a missing DISPLAY on every headless run. PyMJCF never renders,
    so the import sees ``MUJOCO_GL=disable`` unless the user set it; MuJoCo itself was
    imported before and keeps its own choice.
    """
    if os.environ.get("MUJOCO_GL"):
        yield
        return
    os.environ["MUJOCO_GL"] = "disable"
    try:
        yield
    finally:
        os.environ.pop("MUJOCO_GL", None)


with _no_gl_probe():
    from dm_control import mjcf

from snakemj.model import coulomb as coulomb_ground  # noqa: E402
from snakemj.model.coulomb import CoulombContact  # noqa: E402
from snakemj.params import GRAVITY, Controller, ParameterError, Robot  # noqa: E402



@dataclasses.dataclass(frozen=True)
class GroundSpec:
    """What the builder puts in the scene for one ground (:data:`GROUND_SPECS`).

    A ground with ``contacts`` gives every link a collision capsule on the floor plane and
    one contact pair; one without has the viscous law as site actuators at the link
    centres instead (its solver's constraint stage off, their forces and velocities as
    sensors). Of the grounds with contacts, a ``coulomb`` one has gravity, vertical slides,
    Coulomb friction pairs (:mod:`snakemj.model.coulomb`) with their impedances calibrated and the
    regulariser raised after compiling; a ``soft`` one has the soft contact friction of
    :class:`ContactLaw`, its links set ``law.depth`` into the floor (the z offset) and the
    pairs' damping calibrated.
    """

    contacts: bool  # collision capsules and one contact pair per link (else site actuators)
    coulomb: bool  # Coulomb friction: gravity on, the chain resting on the floor
    soft: bool  # MuJoCo's soft contact friction tuned to the viscous law, links sunk law.depth
    # The joint servo's stiffness over the report's (Controller.fitted): on Coulomb friction
    # the joints' load does not vanish with the gait's speed, and the loop's lag, about
    # torque / kp, moves a slow gait's speed by per cent at the report's gains.
    servo_stiffness: float = 1.0

    def __post_init__(self) -> None:
        if (self.coulomb or self.soft) != self.contacts or (self.coulomb and self.soft):
            raise ValueError(f"a ground with contacts is either Coulomb or soft: {self}")


# The one place where the builder reads a ground's name.
GROUND_SPECS: dict[str, GroundSpec] = {
    "contact": GroundSpec(contacts=True, coulomb=False, soft=True),
    "viscous": GroundSpec(contacts=False, coulomb=False, soft=False),
    "coulomb": GroundSpec(contacts=True, coulomb=True, soft=False, servo_stiffness=2.0),
}
GROUNDS: tuple[str, ...] = tuple(GROUND_SPECS)
# The MJCF files ship inside the package, so a wheel finds them from any directory.
MODELS_DIR = pathlib.Path(str(importlib.resources.files("snakemj.model") / "xml"))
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


def ground_spec(ground: str) -> GroundSpec:
    """What the builder puts in the scene for ``ground`` (:class:`GroundSpec`).

    Raises:
        ParameterError: for an unknown ground, listing the allowed names.
    """
    return GROUND_SPECS[check_ground(ground)]


def contact_geom(robot: Robot) -> list[float]:
    """``fromto`` of a link's collision capsule, in the link frame, m.

    A capsule tilted 45 degrees up from the link centre: only its lower end
    sphere reaches the plane, so MuJoCo makes exactly one contact per link,
    directly below the centre, and takes the capsule axis projected on the
    plane (the link axis) as the contact's first tangent. The friction law
    therefore acts at the centre in the link frame; the sliding case's
    rotational term comes from the contact's torsional friction (condim 4).
    One contact per link instead of two (the ends of a flat capsule) halves the
    contact rows the solver handles each step.
    """
    r = robot.radius
    return [0.0, 0.0, 0.0, r, 0.0, r]


def pair_friction(robot: Robot, law: "ContactLaw") -> list[float]:
    """``friction`` of a link's contact pair: (mu_t, mu_n, mu_rot, 0, 0).

    MuJoCo's regulariser of an elliptic-cone friction row scales as 1/mu^2, so
    with one damping b per contact the rows act as b mu_i^2 / (R_0 mu_0^2): the
    coefficients keep the ratios of c_t : c_n : c_rot when mu_n / mu_t =
    sqrt(c_n / c_t) and mu_rot / mu_n = sqrt(c_rot / c_n) = sqrt(J / m), m.
    :func:`calibrate_friction_damping` checks the ratios on the compiled model.
    """
    mu_n = law.mu_t * (math.sqrt(robot.c_n / robot.c_t) if robot.c_t > 0 else 1.0e3)
    mu_rot = mu_n * math.sqrt(robot.inertia / robot.mass) if robot.friction == "sliding" else 0.0
    return [law.mu_t, mu_n, mu_rot, 0.0, 0.0]


def build_mjcf(
    robot: Robot,
    *,
    ground: str = "contact",
    controller: Controller = Controller(),
    timestep: float = 2.0e-3,
    integrator: str = "RK4",
    law: ContactLaw = ContactLaw(),
    friction_damping: np.ndarray | None = None,
    coulomb: CoulombContact = CoulombContact(),
    impedance: np.ndarray | None = None,
) -> mjcf.RootElement:
    """Build the scene as a PyMJCF tree.

    Args:
        robot: the robot parameters.
        ground: ``contact``, ``viscous`` or ``coulomb``.
        controller: joint PD gains.
        timestep: s. integrator: MuJoCo integrator name.
        law: soft-contact settings (``contact`` ground only).
        friction_damping: (n,) solreffriction damping b per link contact; ``None``
            puts 1 (:func:`scene` puts the calibrated values).
        coulomb: Coulomb-contact settings (``coulomb`` ground only).
        impedance: (n,) solimp d per link contact (``coulomb``); ``None`` puts
            ``coulomb.impedance`` everywhere (:func:`scene` puts the calibrated values).

    Returns:
        The mjcf root element (call ``to_xml_string()`` or compile with
        :func:`compile_model`).

    Raises:
        ParameterError: for an unknown ground.
    """
    spec = ground_spec(ground)
    n, l = robot.n_links, robot.half_length
    root = mjcf.from_path(str(BASE_XML))
    root.model = f"snake{n}_{ground}_{robot.friction}"
    root.option.timestep = timestep
    root.option.integrator = integrator
    if spec.soft:
        root.option.impratio = law.impratio
        # The soft, unbinding contacts make the solver's cost quadratic, so one Newton
        # iteration from the unconstrained acceleration is exact; starting it from the
        # last step's solution only adds a cost evaluation (results equal to 1e-13).
        root.option.flag.warmstart = "disable"
    d = np.full(n, coulomb.impedance) if impedance is None else np.asarray(impedance, dtype=float)
    regulariser = (1.0 - d[0]) / d[0]  # times link 0's inverse weight: set below
    if spec.coulomb:
        root.option.gravity = [0.0, 0.0, -GRAVITY]
        root.option.solver, root.option.tolerance = coulomb.solver, coulomb.tolerance
    _add_links(root, robot, spec, law, coulomb.own_heights)
    if spec.coulomb:
        weight0 = _inverse_weights(root, robot)
        regulariser *= weight0[0]
        # impratio = R / R_f: the friction rows' regulariser is R_f on every contact.
        root.option.impratio = regulariser / coulomb_ground.friction_regulariser(robot, coulomb)
        coulomb_ground.add_pairs(root, robot, coulomb, d, regulariser)
    elif spec.soft:
        _add_contact_pairs(root, robot, law, friction_damping)
    else:
        _add_viscous_actuators(root, robot)
        # No contacts or constraints to solve: skipping that pipeline saves ~8 % per step.
        root.option.flag.constraint = "disable"
    _add_joint_actuators(root, robot, controller)
    _add_sensors(root, robot, spec)
    root.worldbody.add(
        "camera", name="track", mode="trackcom", pos=[0, -3.0 * n * l, 2.5 * n * l],
        xyaxes=[1, 0, 0, 0, 0.64, 0.77],
    )
    root.worldbody.add("camera", name="top", mode="trackcom", pos=[0, 0, 4.0 * n * l])
    return root


def _add_links(root, robot: Robot, spec: GroundSpec, law: ContactLaw, own_heights: bool) -> None:
    """The chain of links: bodies, joints, inertia, visual capsules, centre sites, contact capsules.

    On a coulomb ground (the ``coulomb`` one) every link but the first gets its own vertical
    slide when ``own_heights`` (:class:`~snakemj.model.coulomb.CoulombContact`).
    """
    n, l, r = robot.n_links, robot.half_length, robot.radius
    z0 = r - law.depth if spec.soft else r
    inertia = robot.inertia
    parent = root.worldbody
    for i in range(n):
        pos = [0.0, 0.0, z0] if i == 0 else [2 * l, 0.0, 0.0]
        body = parent.add("body", name=f"link{i}", pos=pos, childclass="snake")
        if i == 0:
            body.add("joint", name="root_x", type="slide", axis=[1, 0, 0])
            body.add("joint", name="root_y", type="slide", axis=[0, 1, 0])
            if spec.coulomb:
                # Vertical only: the chain settles on the floor but never tilts or rolls.
                body.add("joint", name="root_z", type="slide", axis=[0, 0, 1])
            body.add("joint", name="root_yaw", type="hinge", axis=[0, 0, 1])
        else:
            body.add("joint", name=f"joint{i - 1}", pos=[-l, 0, 0])
            if spec.coulomb and own_heights:
                # Each link its own height, so that each carries its own weight.
                body.add("joint", name=f"link{i}_z", type="slide", axis=[0, 0, 1])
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
        if spec.contacts:
            body.add(
                "geom",
                name=f"link{i}_contact",
                dclass="contact",
                fromto=contact_geom(robot),
                size=[r],
            )
        parent = body


def _inverse_weights(root, robot: Robot) -> np.ndarray:
    """MuJoCo's inverse weight (``body_invweight0``, translation) of each link body, 1/kg."""
    model = mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())
    return np.array([model.body_invweight0[model.body(f"link{i}").id, 0]
                     for i in range(robot.n_links)])


def _add_contact_pairs(root, robot: Robot, law: ContactLaw, damping: np.ndarray | None) -> None:
    b = np.ones(robot.n_links) if damping is None else np.asarray(damping, dtype=float)
    d = law.impedance
    for i in range(robot.n_links):
        root.contact.add(
            "pair",
            name=f"ground{i}",
            geom1="floor",
            geom2=f"link{i}_contact",
            condim=4 if robot.friction == "sliding" else 3,
            friction=pair_friction(robot, law),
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


def _add_sensors(root, robot: Robot, spec: GroundSpec) -> None:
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
    if not spec.contacts:
        for act in root.find_all("actuator"):
            if act.name.startswith("friction"):
                s.add("actuatorfrc", name=f"{act.name}_frc", actuator=act.name)
                s.add("actuatorvel", name=f"{act.name}_vel", actuator=act.name)
    elif spec.coulomb:
        coulomb_ground.add_sensors(root, robot)


def compile_model(root: mjcf.RootElement) -> mujoco.MjModel:
    """Compile a PyMJCF tree into an MjModel (assets included)."""
    return mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())


def calibrate_friction_damping(robot: Robot, law: ContactLaw = ContactLaw(), **build) -> np.ndarray:
    """solreffriction damping b per link so that each contact's friction is -c v exactly.

    Compiles the scene with b = 1, reads MuJoCo's regulariser ``efc_R`` of the
    friction rows of each link's contact (first tangent = link axis, second =
    link normal, then torsion when sliding) and returns b_i = c_n R_i of the
    normal row. The rows then act as b / R: c_n by construction, c_t and c_rot
    through the friction ratios of :func:`pair_friction`, checked here.

    Raises:
        RuntimeError: if the compiled model does not have one contact per link,
            or its friction rows do not give c_t and c_rot (a regulariser law
            other than the one :func:`pair_friction` assumes).
    """
    root = build_mjcf(robot, ground="contact", law=law, **build)
    model = compile_model(root)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    if data.ncon != robot.n_links:
        raise RuntimeError(f"expected {robot.n_links} ground contacts, found {data.ncon}")
    b = np.zeros(robot.n_links)
    for c in data.contact[: data.ncon]:
        link = int(model.geom_bodyid[c.geom2]) - 1
        R = data.efc_R[c.efc_address:c.efc_address + c.dim]
        b[link] = robot.c_n * R[2]
        wanted = {"c_t": (robot.c_t, R[1])}
        if robot.friction == "sliding":
            wanted["c_rot"] = (robot.c_rot, R[3])
        for name, (target, r_row) in wanted.items():
            if target > 0 and not math.isclose(b[link] / r_row, target, rel_tol=1e-9):
                raise RuntimeError(
                    f"contact friction of link {link} gives {name} = {b[link] / r_row:.6g}, "
                    f"expected {target:.6g}: MuJoCo's friction regulariser law changed"
                )
    return b


def scene(
    robot: Robot,
    *,
    ground: str = "contact",
    controller: Controller = Controller(),
    timestep: float = 2.0e-3,
    integrator: str = "RK4",
    law: ContactLaw = ContactLaw(),
    coulomb: CoulombContact = CoulombContact(),
) -> mjcf.RootElement:
    """The complete, calibrated scene for ``robot`` (the one entry point for consumers)."""
    spec = ground_spec(ground)
    build = dict(controller=controller, timestep=timestep, integrator=integrator)
    if spec.soft:
        damping = calibrate_friction_damping(robot, law, **build)
        return build_mjcf(robot, ground=ground, law=law, friction_damping=damping, **build)
    if spec.coulomb:
        root = build_mjcf(robot, ground=ground, coulomb=coulomb, **build)
        d = coulomb_ground.impedances(robot, _inverse_weights(root, robot), coulomb)
        return build_mjcf(robot, ground=ground, coulomb=coulomb, impedance=d, **build)
    return build_mjcf(robot, ground=ground, **build)
