"""The ``coulomb`` ground: MuJoCo's elliptic-cone contacts as Coulomb friction.

Each link rests on the floor under gravity through one contact below its centre
(the tilted collision capsule of :func:`snakemj.model.mjcf.contact_geom`; MuJoCo takes
that capsule's axis projected on the plane, the link axis, as the first contact
tangent). A vertical slide on every link lets each settle and carry its own weight; the
chain cannot tilt or roll.
The pair's ``friction`` is (mu_t, mu_n, mu_r) along the link, across it and about the
normal (condim 4 when sliding, 3 when rolling), and MuJoCo's elliptic cone
``sum (f_k / mu_k)^2 <= N^2`` with the maximum-dissipation direction gives, for a link
that slips at u = (v_t, v_n, r),

    f_k = -N mu_k^2 u_k / sqrt(sum_j mu_j^2 u_j^2),

the anisotropic Coulomb law. MuJoCo's soft contact does not give that law as it stands;
four settings, each measured, make it do so:

* **The friction acts on a biased slip, by J' q' / b.** On a slipping contact MuJoCo's
  friction force is the elliptic law taken at u + J q'' / b (b the friction damping of
  ``solreffriction``): the solver drives each friction row's acceleration J q'' towards
  the reference -b u. J q'' is the slip's rate of change less J' q', the part of the
  contact point's acceleration that the joints' rates make alone: the centripetal
  acceleration c_i = sum_j (N_ij - N_0j) theta_j'^2 e_j of link i's centre relative to the
  root (link 0), seen in the contact frame (e_j the link directions, N the chain matrix of
  eq. 11). So the friction opposes u - c / b, not u: the law's direction is biased by
  l theta'^2 / b against slips of order l theta', which costs speed, most on the slow
  gaits whose speed is a small residue of large slips, and shrinks as 1/b.
  The perfect-tracking model given the same bias reproduces MuJoCo's speed, so what the
  bias leaves out (the contact frame's own turning, the rest of J' q', and the slip's rate
  u' / b, a time shift) moves the speed far less than the bias itself
  (``scripts/probe_coulomb_gap.py``, ``renders/benchmarks/coulomb_gap.md``). Hence a large
  ``friction_damping``, 1e6 /s, which makes the bias too small to move the speed measurably
  (docs/coulomb-friction.md gives the speed gap at four dampings).
* **The friction rows' regulariser sets the stick.** A stuck contact obeys
  f = -(b u + J q'') / R_f: a viscous core f = -(b / R_f) u, which reaches the cone at the
  slip ``core_speed``, and relaxes at the rate b A / (A + R_f) (A the contact's inverse
  inertia). With R_f = b mu_max v_c / (m g mu_t^2) (:func:`friction_regulariser`, MuJoCo
  scales the rows as 1 / mu_k^2) the core is the analytic model's regularised law at small
  slip, f_k = -m g mu_k^2 u_k / (mu_max v_c), and its fastest rate is g mu_max / v_c,
  whatever b: ``core_speed`` = 1.5e-3 m/s gives 1300 /s, which RK4 resolves up to 2.1 ms
  (``Simulation.max_timestep`` is 1.75 ms at most), where the analytic model has
  v_reg = 1e-3 m/s and the same rate law.
* **The normal rows are soft.** MuJoCo's convex contact model couples the normal force to
  the slip through the cone: a slipping contact pushes the bodies apart by the share
  b |(mu_t v_t, mu_n v_n)| / (m g R) of its weight, R the normal rows' regulariser, and
  where that exceeds the contact's penetration the contact is lost. So R is raised with b
  to keep that share at ``push`` per m/s of weighted slip: R = b / (m g push). MuJoCo's
  impedance floor (1e-4) caps R at about 1e4 times the link's inverse weight, so the MJCF
  sets it as large as MuJoCo allows (impedance d near 1e-4) and :func:`regularise` raises
  it on the compiled model, scaling ``body_invweight0`` (from which MuJoCo forms R) with
  the pairs' direct ``solref`` and ``impratio``: the normal spring-damper (a critically
  damped vertical mode of ``vertical_frequency``, set directly whatever d is) and the
  friction rows' R_f stay as they are, and only the push shrinks. The file under
  ``snakemj/model/xml/`` is the MJCF before that step: loaded on its own, its contacts
  push about 800 times harder (the default robot) and lose the floor on fast slips.
* **Each link its own height.** The planar n-link model takes each link's normal force
  as its weight. A chain rigid in height would have one vertical degree of freedom, and
  how its weight is shared among the n contacts would be decided by their regularisers
  alone; in motion the push above then shifts weight towards the faster-slipping links
  (docs/coulomb-friction.md). So every link has its own
  vertical slide: the push lifts it a little, but its mean normal force over a period is
  m g exactly. The pairs share one regulariser R and one reference stiffness K d
  (R = (1 - d) / d times MuJoCo's inverse weight of the link, which differs along the
  chain, so each pair gets its own d): every contact is the same spring-damper.

**The solver.** MuJoCo's conjugate-gradient solver at a tolerance of 1e-10: there it stays
close to the Newton solver at 1e-12 in power and speed at less CPU time than Newton, where
MuJoCo's default tolerance of 1e-8 leaves it much further off (docs/coulomb-friction.md gives
the differences).

Why not MuJoCo's noslip solver (hard friction after the main solve, normal forces
untouched): it removes the push, but its per-contact QCQP stops after 20 Newton
iterations, too few for a slipping contact whose multiplier is 1e4 times the smallest
scaled inverse inertia (mu_t = 0.1): it leaves the friction direction off by a few per cent
of mu N, and the speed low (docs/coulomb-friction.md).
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np

from snakemj.params import GRAVITY, ParameterError, Robot

MIN_IMPEDANCE = 1.0e-4  # MuJoCo's mjMINIMP: solimp values are clamped to at least this


@dataclasses.dataclass(frozen=True)
class CoulombContact:
    """Soft-contact settings of the ``coulomb`` ground (see the module docstring)."""

    impedance: float = 1.2e-4  # solimp d of the link with the smallest inverse weight (>= 1e-4)
    vertical_frequency: float = 100.0  # rad/s, critically damped; rest penetration g / w^2 = 1 mm
    friction_damping: float = 1.0e6  # 1/s, b of the friction rows (solreffriction)
    core_speed: float = 1.5e-3  # m/s, slip at which a stuck contact's viscous core meets the cone
    push: float = 0.025  # s/m, share of the weight the cone's push takes per m/s of weighted slip
    own_heights: bool = True  # a vertical slide on every link (False: on the root only)
    solver: str = "CG"  # MuJoCo's constraint solver on this ground
    tolerance: float = 1.0e-10  # and its tolerance

    def __post_init__(self) -> None:
        for name in ("vertical_frequency", "friction_damping", "core_speed", "push",
                     "tolerance"):
            value = float(getattr(self, name))
            if not (np.isfinite(value) and value > 0):
                raise ParameterError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if self.solver not in ("PGS", "CG", "Newton"):
            raise ParameterError(f"solver must be PGS, CG or Newton, got {self.solver!r}")
        if not MIN_IMPEDANCE <= self.impedance < 1.0:
            raise ParameterError(
                f"impedance must be in [{MIN_IMPEDANCE:g}, 1), got {self.impedance!r}")

    def rest_depth(self) -> float:
        """Penetration of every contact at rest, m: g / w^2."""
        return GRAVITY / self.vertical_frequency**2

    def stick_rate(self, robot: Robot) -> float:
        """Fastest relaxation of a stuck contact, 1/s: g mu_max / ``core_speed``.

        For an inverse inertia of 1/m at the contact, the link's own; a chain's stuck
        contacts relax at most this fast (their inverse inertia is at most 1/m).
        """
        return GRAVITY * max(robot.mu_t, robot.mu_n) / self.core_speed


def friction_regulariser(robot: Robot, coulomb: CoulombContact) -> float:
    """R_f, the regulariser of a contact's first friction row (along the link), 1/kg.

    b mu_max v_c / (m g mu_t^2): MuJoCo gives row k the regulariser R_f mu_t^2 / mu_k^2,
    so a stuck contact's force -(b / R_k) u_k is the analytic law's core at small slip,
    -m g mu_k^2 u_k / (mu_max v_c), on every row (the torsional one too).
    """
    mu_max = max(robot.mu_t, robot.mu_n)
    return (coulomb.friction_damping * mu_max * coulomb.core_speed
            / (robot.mass * GRAVITY * robot.mu_t**2))


def normal_regulariser(robot: Robot, coulomb: CoulombContact) -> float:
    """R of the normal rows, 1/kg: b / (m g push), the cone's push kept at ``coulomb.push``."""
    return coulomb.friction_damping / (robot.mass * GRAVITY * coulomb.push)


def pair_friction(robot: Robot) -> list[float]:
    """``friction`` of a link's contact pair: (mu_t, mu_n, mu_r, 0, 0), mu_r in m."""
    return [robot.mu_t, robot.mu_n, robot.mu_r, 0.0, 0.0]


def impedances(robot: Robot, inverse_weight: np.ndarray, coulomb: CoulombContact) -> np.ndarray:
    """solimp d per link that gives every contact the same normal regulariser R.

    MuJoCo sets R = (1 - d) / d * w, w the link body's inverse weight
    (``body_invweight0``); the link with the smallest w gets ``coulomb.impedance``.

    Args:
        inverse_weight: (n,) w of the link bodies, 1/kg.

    Returns:
        (n,) impedances d, each >= ``coulomb.impedance``.
    """
    w = np.asarray(inverse_weight, dtype=float)
    regulariser = (1.0 - coulomb.impedance) / coulomb.impedance * w.min()
    return w / (regulariser + w)


def add_pairs(root, robot: Robot, coulomb: CoulombContact, impedance: np.ndarray, regulariser: float
              ) -> None:
    """One ``<pair>`` per link between the floor and the link's collision capsule.

    With direct (negative) ``solref`` MuJoCo uses K = -solref[0] / d^2 and
    B = -solref[1] / d, and the normal rows act, for R much larger than the inverse
    inertia, as f = (K d |pos| + B v) / R per contact: the values below make that
    m w^2 |pos| + 2 m w v on every link, whatever its d.

    Args:
        impedance: (n,) solimp d per link (:func:`impedances`).
        regulariser: R, the same for every contact, 1/kg.
    """
    w = coulomb.vertical_frequency
    stiffness, damping = robot.mass * w * w * regulariser, 2.0 * robot.mass * w * regulariser
    for i, d in enumerate(np.asarray(impedance, dtype=float)):
        root.contact.add(
            "pair", name=f"ground{i}", geom1="floor", geom2=f"link{i}_contact",
            condim=4 if robot.friction == "sliding" else 3,
            friction=pair_friction(robot),
            solimp=[d, d, 0.001, 0.5, 2.0],
            solref=[-stiffness * d, -damping * d],
            # Friction rows have no stiffness; their damping is B = -solreffriction[1] / d.
            solreffriction=[-1.0e-9, -coulomb.friction_damping * d],
            margin=0.0,
        )


def regularise(model: mujoco.MjModel, robot: Robot, coulomb: CoulombContact) -> float:
    """Raise the compiled model's normal regulariser R to :func:`normal_regulariser`, in place.

    MuJoCo forms each contact's R from its bodies' ``body_invweight0``; scaling every
    body's by k scales every constraint row's R by k. The pairs' direct ``solref`` is scaled
    with it (the normal rows act as solref / R: the spring-damper stays) and ``impratio``
    too (the friction rows' R / impratio: R_f stays), so only the cone's push shrinks.
    Nothing is changed where the MJCF's R is already as large.

    Returns:
        k, the factor applied (1 where nothing changed).

    Raises:
        RuntimeError: if the model's pairs do not share one normal regulariser.
    """
    d = model.pair_solimp[:, 0]
    weights = model.body_invweight0[model.geom_bodyid[model.pair_geom2], 0]
    now = (1.0 - d) / d * weights
    if not np.allclose(now, now[0], rtol=1e-9):
        raise RuntimeError(f"the contacts' normal regularisers differ: {now}")
    k = max(1.0, normal_regulariser(robot, coulomb) / float(now[0]))
    model.body_invweight0[:] *= k
    model.pair_solref[:] *= k
    model.opt.impratio *= k
    return k


MIN_MUJOCO = (3, 3, 5)  # the first MuJoCo with the contact sensor the ground reads


def check_mujoco(version: str | None = None) -> None:
    """Raise if the installed MuJoCo predates the contact sensor.

    Raises:
        ParameterError: naming the installed version and the one the ground needs.
    """
    version = mujoco.__version__ if version is None else version
    parts = tuple(int(p) for p in version.split(".")[:3] if p.isdigit())
    if parts < MIN_MUJOCO:
        need = ".".join(map(str, MIN_MUJOCO))
        raise ParameterError(f"the coulomb ground needs MuJoCo >= {need} (contact sensors), "
                             f"installed {version}: pip install 'mujoco>={need}'")


def add_sensors(root, robot: Robot) -> None:
    """Per link: the contact's presence, force and torque (contact frame), and its velocity.

    ``found`` (1), ``force`` (normal, first and second tangent) and ``torque`` (about the
    normal, then two zeros); the velocimeter and gyro at the link centre (link frame),
    which is the contact point's velocity (the link does not tilt). The frictional
    dissipation and the check that every contact persists are read from these.
    """
    check_mujoco()
    for i in range(robot.n_links):
        root.sensor.add("contact", name=f"ground{i}_contact", geom1="floor",
                        geom2=f"link{i}_contact", num=1, data="found force torque")
        root.sensor.add("velocimeter", name=f"link{i}_vel", site=f"link{i}_centre")
        root.sensor.add("gyro", name=f"link{i}_rate", site=f"link{i}_centre")


def _rest_data(model: mujoco.MjModel, depth: float) -> mujoco.MjData:
    """The straight chain at rest with every contact ``depth`` (m) deep, forward-computed."""
    data = mujoco.MjData(model)
    data.qpos[model.jnt_qposadr[model.joint("root_z").id]] = -depth
    mujoco.mj_forward(model, data)
    return data


def rest_height(model: mujoco.MjModel) -> float:
    """root_z (m, negative: a penetration) at which the contacts carry the chain's weight at rest.

    At rest the normal force is affine in the penetration, so two probes give it exactly;
    every link then carries m g (one regulariser for all, :func:`impedances`).

    Raises:
        RuntimeError: if a probe does not find one contact per link.
    """
    links = model.npair
    probe = 0.01 * float(model.geom_size[model.geom("link0_contact").id, 0])
    loads = []
    for depth in (probe, 2.0 * probe):
        data = _rest_data(model, depth)
        if data.ncon != links:
            raise RuntimeError(f"expected {links} ground contacts, found {data.ncon}")
        loads.append(sum(data.efc_force[c.efc_address] for c in data.contact[:data.ncon]))
    slope = (loads[1] - loads[0]) / probe
    weight = -float(model.opt.gravity[2]) * float(model.body_mass.sum())
    return -(probe + (weight - loads[0]) / slope)


def tangent_signs(model: mujoco.MjModel) -> np.ndarray:
    """Sign of each contact's first tangent along its link's axis (the straight chain at rest).

    Returns:
        (n,) +1 or -1 per link, in link order.

    Raises:
        RuntimeError: if a link has no contact or its first tangent is not along the
            link axis (MuJoCo's capsule-plane frame would have changed).
    """
    data = _rest_data(model, -rest_height(model))
    first = model.body("link0").id
    signs = np.zeros(model.npair)
    for c in data.contact[:data.ncon]:
        body = int(model.geom_bodyid[c.geom2])
        axis = data.xmat[body].reshape(3, 3)[:, 0]
        signs[body - first] = float(np.dot(c.frame[3:6], axis))
    if not np.allclose(np.abs(signs), 1.0, atol=1e-9):
        raise RuntimeError(f"contact tangents are not along the link axes: {signs}")
    return np.sign(signs)
