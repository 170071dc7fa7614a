"""Parameters of the robot, the gait, the controller and the simulation.

All parameters are frozen dataclasses in SI units (angles in radians unless a name
says ``_deg``). Sweeps use :func:`dataclasses.replace`; validation happens in
``__post_init__`` so that an invalid value never reaches the physics.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import numpy as np

FrictionCase = Literal["sliding", "rolling"]
FRICTION_CASES: tuple[str, ...] = ("sliding", "rolling")
INTEGRATORS: tuple[str, ...] = ("RK4", "implicitfast", "implicit", "Euler")
GRAVITY = 9.81  # m/s^2, the weight on the ``coulomb`` ground (the only ground with gravity)
COULOMB_FRICTION: tuple[str, ...] = ("mu_t", "mu_n")  # Robot fields of the coulomb ground only
RADIUS_PER_HALF_LENGTH = 0.05  # a link's default capsule radius over its half-length l


class ParameterError(ValueError):
    """A user-supplied parameter is invalid; the message says what is allowed."""


def _require_finite(name: str, value: float) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(value):
        raise ParameterError(f"{name} must be finite, got {value!r}")
    return value


def _require_positive(name: str, value: float) -> float:
    value = _require_finite(name, value)
    if value <= 0.0:
        raise ParameterError(f"{name} must be > 0, got {value!r}")
    return value


def _require_non_negative(name: str, value: float) -> float:
    value = _require_finite(name, value)
    if value < 0.0:
        raise ParameterError(f"{name} must be >= 0, got {value!r}")
    return value


def require_int(name: str, value: object, *, minimum: int, maximum: int | None = None) -> int:
    """Return ``value`` as an int if it is an integer (not a bool) in [minimum, maximum].

    Raises:
        ParameterError: for a non-integer (a float such as 2.0 included) or a value
            out of range; the message names the parameter and the allowed range.
    """
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ParameterError(f"{name} must be an integer, got {value!r}")
    if value < minimum or (maximum is not None and value > maximum):
        allowed = f">= {minimum}" if maximum is None else f"{minimum}-{maximum}"
        raise ParameterError(f"{name} must be {allowed}, got {value!r}")
    return int(value)


def require_choice(name: str, value: str, allowed: tuple[str, ...]) -> str:
    """Return ``value`` if it is one of ``allowed``.

    Raises:
        ParameterError: naming the parameter and listing the allowed values.
    """
    if value not in allowed:
        raise ParameterError(f"{name} must be one of {', '.join(allowed)}, got {value!r}")
    return value


@dataclasses.dataclass(frozen=True)
class Robot:
    """The planar n-link snake of the report's section 2.

    Friction coefficients are per link: a link moving normal to itself at 1 m/s
    feels ``c_n`` newtons in total (eq. 18-19).

    ``mu_t`` and ``mu_n`` are the Coulomb friction coefficients of the
    ``coulomb`` ground, along and across the link; the other grounds ignore them,
    and they enter no settings key but the coulomb ground's (:func:`robot_settings`).
    The defaults are the sliding coefficients of snakes on cloth measured by Hu,
    Nirody, Scott & Shelley, "The mechanics of slithering locomotion", PNAS 106,
    10081 (2009): forward 0.11, backward 0.14, transverse 0.20. A MuJoCo contact's
    friction is symmetric in the sliding direction, so the forward/backward
    asymmetry cannot be expressed: ``mu_t`` is the forward value.

    ``radius`` left out is l / 20 (0.05 m for the report's l = 1 m); ``dataclasses.replace``
    of ``half_length`` alone keeps the old radius.
    """

    n_links: int = 6  # links (the report leaves n open; six as in Mehta et al. 2008)
    mass: float = 1.0  # kg, per link
    half_length: float = 1.0  # m, l (link length is 2 l)
    radius: float | None = None  # m, capsule radius (drawing and contact only); None: l / 20
    c_t: float = 0.1  # N s/m, tangential viscous coefficient per link
    c_n: float = 10.0  # N s/m, normal viscous coefficient per link
    friction: FrictionCase = "sliding"  # 'sliding' (eq. 5 torque) or 'rolling' (none)
    mu_t: float = 0.11  # Coulomb friction coefficient along the link (coulomb ground), dimensionless
    mu_n: float = 0.20  # Coulomb friction coefficient across the link (coulomb ground), dimensionless

    def __post_init__(self) -> None:
        object.__setattr__(self, "n_links", require_int("n_links", self.n_links, minimum=2))
        if self.radius is None:  # in proportion to the link: 0.05 m for the report's l = 1 m
            object.__setattr__(self, "radius", RADIUS_PER_HALF_LENGTH
                               * _require_positive("half_length", self.half_length))
        # Zero Coulomb friction is refused too: the Coulomb law then has no friction at all.
        for name in ("mass", "half_length", "radius") + COULOMB_FRICTION:
            object.__setattr__(self, name, _require_positive(name, getattr(self, name)))
        for name in ("c_t", "c_n"):
            object.__setattr__(self, name, _require_non_negative(name, getattr(self, name)))
        require_choice("friction", self.friction, FRICTION_CASES)

    @property
    def inertia(self) -> float:
        """J = m l^2 / 3, kg m^2: a slender rod of length 2 l about its centre."""
        return self.mass * self.half_length**2 / 3.0

    @property
    def total_mass(self) -> float:
        """M = n m, kg (eq. 8)."""
        return self.n_links * self.mass

    @property
    def c_rot(self) -> float:
        """Rotational viscous coefficient, N m s/rad: c_n J/m when sliding (eq. 5), else 0."""
        return self.c_n * self.inertia / self.mass if self.friction == "sliding" else 0.0

    @property
    def mu_r(self) -> float:
        """Torsional Coulomb friction coefficient, m: mu_n l / sqrt(3) when sliding, else 0.

        The Coulomb analogue of eq. 5: a link turning at r about its centre while its centre
        slides across at v_n slips across at v_n + s r at s in [-l, l], whose mean square
        is v_n^2 + (l^2 / 3) r^2, so the rotation counts with the lever l / sqrt(3).
        """
        return self.mu_n * self.half_length / math.sqrt(3.0) if self.friction == "sliding" else 0.0


def robot_settings(robot: Robot, *, coulomb: bool) -> dict:
    """The robot's fields as they enter a settings key (a JSON-ready dict).

    The Coulomb friction coefficients (``mu_t``, ``mu_n``) are kept for a coulomb ground only:
    the other grounds ignore them, so their keys leave the fields out, and every stored
    result keeps its key.

    Args:
        robot: the robot. coulomb: whether the settings are for a Coulomb ground
            (:attr:`snakemj.engine.setup.Setup.coulomb`).

    Returns:
        ``dataclasses.asdict(robot)``, without ``mu_t`` and ``mu_n`` unless ``coulomb``.
    """
    fields = dataclasses.asdict(robot)
    if not coulomb:
        for name in COULOMB_FRICTION:
            fields.pop(name)
    return fields


@dataclasses.dataclass(frozen=True)
class Gait:
    """Serpenoid gait phi_i = alpha sin(omega t + (i-1) beta) (eq. 20).

    Any finite alpha and beta are accepted (a negative beta reverses the wave);
    the report's bounds are enforced by :class:`SearchSpace`, not here.
    """

    alpha: float  # rad, joint amplitude
    beta: float  # rad, phase lag between consecutive joints
    omega: float  # rad/s, angular frequency

    def __post_init__(self) -> None:
        object.__setattr__(self, "alpha", _require_finite("alpha", self.alpha))
        object.__setattr__(self, "beta", _require_finite("beta", self.beta))
        object.__setattr__(self, "omega", _require_positive("omega", self.omega))

    @classmethod
    def from_degrees(cls, alpha_deg: float, beta_deg: float, omega: float) -> "Gait":
        """Build a gait from alpha and beta in degrees and omega in rad/s."""
        a = _require_finite("alpha", alpha_deg)
        b = _require_finite("beta", beta_deg)
        return cls(math.radians(a), math.radians(b), omega)

    @property
    def period(self) -> float:
        """Gait period 2 pi / omega, s."""
        return 2.0 * math.pi / self.omega

    def as_array(self) -> np.ndarray:
        """(alpha, beta, omega) as a float array of shape (3,)."""
        return np.array([self.alpha, self.beta, self.omega])


@dataclasses.dataclass(frozen=True)
class SearchSpace:
    """Bounds of the gait variables (eq. 24): alpha 3-90 deg, beta 6-180 deg, omega 0.5-5 rad/s."""

    alpha_deg: tuple[float, float] = (3.0, 90.0)  # deg
    beta_deg: tuple[float, float] = (6.0, 180.0)  # deg
    omega: tuple[float, float] = (0.5, 5.0)  # rad/s

    def __post_init__(self) -> None:
        for name in ("alpha_deg", "beta_deg", "omega"):
            lo, hi = (float(v) for v in getattr(self, name))
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ParameterError(f"{name} bounds must be finite with lo < hi, got {(lo, hi)}")
            object.__setattr__(self, name, (lo, hi))
        if self.omega[0] <= 0:
            raise ParameterError(f"omega lower bound must be > 0, got {self.omega[0]}")

    @property
    def lower(self) -> np.ndarray:
        """Lower bounds (alpha rad, beta rad, omega rad/s), shape (3,)."""
        return np.array(
            [math.radians(self.alpha_deg[0]), math.radians(self.beta_deg[0]), self.omega[0]]
        )

    @property
    def upper(self) -> np.ndarray:
        """Upper bounds (alpha rad, beta rad, omega rad/s), shape (3,)."""
        return np.array(
            [math.radians(self.alpha_deg[1]), math.radians(self.beta_deg[1]), self.omega[1]]
        )

    def check(self, gait: Gait) -> None:
        """Raise ParameterError if the gait lies outside the bounds (1e-9 slack for rounding).

        Raises:
            ParameterError: naming the variable, its value and the allowed range.
        """
        values = (
            ("alpha", math.degrees(gait.alpha), self.alpha_deg, "deg"),
            ("beta", math.degrees(gait.beta), self.beta_deg, "deg"),
            ("omega", gait.omega, self.omega, "rad/s"),
        )
        for name, value, (lo, hi), unit in values:
            if not (lo - 1e-9 <= value <= hi + 1e-9):
                raise ParameterError(
                    f"{name} = {value:g} {unit} is outside the allowed range {lo:g}-{hi:g} {unit}"
                )


# The report's robot (m = 1 kg, l = 1 m) and the gains that track it: the reference of the
# gain rule below, which scales them by the links' inertia.
REFERENCE_INERTIA = 1.0 / 3.0  # kg m^2, J = m l^2 / 3 of the report's link
REFERENCE_KP = 1.0e5  # N m/rad
REFERENCE_KD = 200.0  # N m s/rad


@dataclasses.dataclass(frozen=True, eq=False)
class Controller:
    """Joint PD controller with reference velocity: u = kp (phi_r - phi) + kd (phi_r' - phi').

    The report used a PID "following the reference very closely" without gains. A gain
    left out (None) follows the robot (:meth:`fitted`): the report's kp = 1e5 N m/rad and
    kd = 200 N m s/rad scaled by the link inertia J = m l^2 / 3 over the report's 1/3 kg m^2,
    which keeps the joint servo's natural frequency sqrt(kp / J) = 548 rad/s and damping
    ratio kd / (2 sqrt(kp J)) = 0.548 on every robot, so the step that is stable for the
    report's robot is stable for any, and the tracking error stays that of the report's
    robot (about 0.05 deg up to omega = 5 rad/s, power within 0.4 % of perfect tracking).
    :class:`~snakemj.engine.setup.Setup` fits them once; until then an unset gain reads as
    the report's value, so low-level functions given ``Controller()`` run the report's gains.
    A gain given explicitly is kept as it is. (``dataclasses.replace`` passes every field, so
    ``replace(Controller(), kp=...)`` gives the report's kd as if given: write
    ``Controller(kp=...)`` to leave kd to the robot.)
    """

    kp: float | None = None  # N m/rad; None: fitted to the robot (the report's 1e5 for its robot)
    kd: float | None = None  # N m s/rad; None: fitted to the robot (the report's 200 for its robot)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_given", (self.kp is not None, self.kd is not None))
        kp = REFERENCE_KP if self.kp is None else self.kp
        kd = REFERENCE_KD if self.kd is None else self.kd
        object.__setattr__(self, "kp", _require_non_negative("kp", kp))
        object.__setattr__(self, "kd", _require_non_negative("kd", kd))

    @property
    def given(self) -> tuple[bool, bool]:
        """Whether kp and kd were given (True) or follow the robot (False)."""
        return self._given  # type: ignore[attr-defined]

    def fitted(self, robot: "Robot", stiffness: float = 1.0) -> "Controller":
        """The gains for ``robot``: each gain not given scaled from the report's by J / J_ref.

        kp = s 1e5 N m/rad * J / (1/3 kg m^2) and kd = sqrt(s) 200 N m s/rad * J /
        (1/3 kg m^2), with J = m l^2 / 3 (exactly the report's gains for m = 1 kg, l = 1 m
        and s = 1). ``stiffness`` s raises the servo's natural frequency by sqrt(s) at the
        same damping ratio and divides the tracking error under a load, about torque / kp,
        by s; the ground chooses it (:attr:`snakemj.model.mjcf.GroundSpec.servo_stiffness`).

        Raises:
            ParameterError: if ``robot`` is not a :class:`Robot`, or ``stiffness`` is not
                positive.
        """
        if not isinstance(robot, Robot):
            raise ParameterError(f"robot must be a Robot, got {type(robot).__name__}")
        stiffness = _require_positive("stiffness", stiffness)
        scale = robot.mass * robot.half_length**2  # = J / J_ref, exactly 1 for the report's
        kp = self.kp if self.given[0] else REFERENCE_KP * scale * stiffness
        kd = self.kd if self.given[1] else REFERENCE_KD * scale * math.sqrt(stiffness)
        return Controller(kp=kp, kd=kd)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Controller):
            return NotImplemented
        return (self.kp, self.kd, self.given) == (other.kp, other.kd, other.given)

    def __hash__(self) -> int:
        return hash((self.kp, self.kd, self.given))


@dataclasses.dataclass(frozen=True)
class Simulation:
    """How a gait is simulated and measured.

    A run starts on (or near) the periodic orbit (with ``warm_start``, the orbit of
    the PD loop's lagging shape, see :func:`snakemj.engine.analytic_backend.warm_start`;
    on MuJoCo's ``coulomb`` ground its own orbit, :mod:`snakemj.engine.mujoco_coulomb_orbit`),
    settles for ``settle_time`` and then measures ``window``s (see
    :mod:`snakemj.engine.measure`): ``half`` cycles until the body velocity at the two
    ends of one half mirrors within ``steady_rtol`` of the half's speed, or
    ``cycle``s until two consecutive half-cycle averages of power and |CoM
    displacement| agree within ``steady_rtol``; at most ``max_cycles`` (then
    reported as not steady). Each gait's step is the largest ``dt <= max_timestep``
    that divides its half period exactly; with ``power_rtol`` > 0, ``max_timestep``
    is first lowered per gait to meet that accuracy, down to ``min_timestep`` (see
    :func:`snakemj.engine.timestep.timestep_for`).

    Settings keys write ``max_timestep`` under its former name ``timestep``
    (:func:`simulation_settings`), so that every stored result keeps its key.
    """

    max_timestep: float = 1.75e-3  # s, largest step (RK4 is stable to ~2.7 ms; above 1.75 ms the error outgrows dt^4)
    integrator: str = "RK4"  # MuJoCo integrator
    settle_time: float = 0.1  # s, simulated before the first measured half cycle
    min_cycles: float = 0.5  # measured cycles before the steady-state test may pass (multiple of 1/2)
    max_cycles: float = 6.0  # measured cycles at most
    steady_rtol: float = 1.0e-4  # steady test tolerance (see the class docstring)
    power_rtol: float = 5.0e-4  # accuracy target of the power; sets each gait's step (0: off)
    min_timestep: float = 1.25e-4  # s, the smallest step the accuracy target may ask for
    warm_start: bool = True  # start from the periodic orbit of the PD loop (perfect tracking + lag)
    window: str = "half"  # measurement window: half (mirror test) or cycle

    def __post_init__(self) -> None:
        object.__setattr__(self, "max_timestep",
                           _require_positive("max_timestep", self.max_timestep))
        object.__setattr__(
            self, "settle_time", _require_non_negative("settle_time", self.settle_time)
        )
        object.__setattr__(self, "steady_rtol", _require_positive("steady_rtol", self.steady_rtol))
        object.__setattr__(self, "power_rtol", _require_non_negative("power_rtol", self.power_rtol))
        object.__setattr__(self, "min_timestep", _require_positive("min_timestep", self.min_timestep))
        require_choice("integrator", self.integrator, INTEGRATORS)
        require_choice("window", self.window, ("half", "cycle"))
        least = 0.5 if self.window == "half" else 1.0
        for name in ("min_cycles", "max_cycles"):
            value = _require_positive(name, getattr(self, name))
            if value != round(2 * value) / 2:
                raise ParameterError(f"{name} must be a multiple of 1/2, got {value!r}")
            object.__setattr__(self, name, value)
        if not least <= self.min_cycles <= self.max_cycles:
            raise ParameterError(
                f"need {least:g} <= min_cycles <= max_cycles for the {self.window} window, "
                f"got {self.min_cycles:g}, {self.max_cycles:g}"
            )


TIGHT = Simulation(max_timestep=1.25e-4, settle_time=4.0, min_cycles=2, max_cycles=40,
                   steady_rtol=1e-8, power_rtol=0.0, window="cycle")
"""Settings of the tight reference: 0.125 ms everywhere, long settling, whole cycles, 1e-8 steady test."""


_KEY_NAMES = {"max_timestep": "timestep"}  # Simulation field -> its former name, kept in keys


def simulation_settings(sim: Simulation) -> dict:
    """The simulation's fields as they enter a settings key (a JSON-ready dict).

    ``dataclasses.asdict(sim)`` with each renamed field written under its former name
    (``max_timestep`` as ``timestep``), in the field's place, so that every stored
    result keeps its key.
    """
    return {_KEY_NAMES.get(name, name): value for name, value in dataclasses.asdict(sim).items()}
