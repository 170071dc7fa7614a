import dataclasses
import math

import pytest

import numpy as np

from snakemj.params import (
    Controller, Gait, ParameterError, Robot, SearchSpace, Simulation, require_int,
    simulation_settings,
)


def test_robot_defaults_are_the_report_values():
    r = Robot()
    assert (r.n_links, r.mass, r.half_length, r.c_t, r.c_n) == (6, 1.0, 1.0, 0.1, 10.0)
    assert r.inertia == pytest.approx(1.0 / 3.0)  # J = m l^2 / 3
    assert r.total_mass == 6.0  # eq. 8
    assert r.c_rot == pytest.approx(10.0 / 3.0)  # eq. 5: c_n J / m
    assert dataclasses.replace(r, friction="rolling").c_rot == 0.0


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"n_links": 1}, "n_links must be >= 2"),
        ({"n_links": 2.5}, "n_links must be an integer"),
        ({"mass": 0.0}, "mass must be > 0"),
        ({"half_length": -1.0}, "half_length must be > 0"),
        ({"c_t": -0.1}, "c_t must be >= 0"),
        ({"c_n": float("nan")}, "c_n must be finite"),
        ({"friction": "icy"}, "friction must be one of sliding, rolling"),
    ],
)
def test_robot_rejects_bad_values(kwargs, message):
    with pytest.raises(ParameterError, match=message):
        Robot(**kwargs)


def test_require_int_accepts_integers_in_range_only():
    assert require_int("k", np.int64(3), minimum=1) == 3
    assert type(require_int("k", np.int64(3), minimum=1)) is int
    assert require_int("k", 64, minimum=1, maximum=64) == 64
    for value, message in ((True, "k must be an integer, got True"),
                           (2.0, "k must be an integer, got 2.0"),
                           ("3", "k must be an integer"),
                           (0, "k must be >= 1, got 0"),
                           (65, "k must be 1-64, got 65")):
        with pytest.raises(ParameterError, match=message):
            require_int("k", value, minimum=1, maximum=None if value == 0 else 64)


def test_gait_from_degrees_and_period():
    g = Gait.from_degrees(30.0, 60.0, 2.0)
    assert g.alpha == pytest.approx(math.pi / 6) and g.beta == pytest.approx(math.pi / 3)
    assert g.period == pytest.approx(math.pi)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), "x", None])
def test_gait_rejects_non_numbers(bad):
    with pytest.raises(ParameterError):
        Gait(bad, 1.0, 1.0)


def test_gait_rejects_non_positive_omega():
    with pytest.raises(ParameterError, match="omega must be > 0"):
        Gait(0.1, 0.1, 0.0)


def test_search_space_bounds_of_eq_24():
    space = SearchSpace()
    space.check(Gait.from_degrees(3, 6, 0.5))
    space.check(Gait.from_degrees(90, 180, 5.0))
    with pytest.raises(ParameterError, match="alpha = 91 deg is outside the allowed range 3-90 deg"):
        space.check(Gait.from_degrees(91, 60, 2))
    with pytest.raises(ParameterError, match="omega"):
        space.check(Gait.from_degrees(30, 60, 5.5))


def test_controller_and_simulation_validation():
    with pytest.raises(ParameterError):
        Controller(kp=-1.0)
    with pytest.raises(ParameterError, match="integrator"):
        Simulation(integrator="Verlet")
    with pytest.raises(ParameterError, match="min_cycles"):
        Simulation(min_cycles=3, max_cycles=2)
    with pytest.raises(ParameterError, match="window"):
        Simulation(window="quarter")
    with pytest.raises(ParameterError, match="multiple of 1/2"):
        Simulation(max_cycles=2.3)
    with pytest.raises(ParameterError, match="cycle window"):
        Simulation(window="cycle", min_cycles=0.5)
    with pytest.raises(ParameterError, match="max_timestep"):
        Simulation(max_timestep=0.0)


def test_simulation_keys_keep_the_former_name_of_max_timestep():
    """Settings keys write max_timestep as timestep, in its place, so stored results keep their keys."""
    sim = Simulation(max_timestep=1e-3)
    fields = dataclasses.asdict(sim)
    key = simulation_settings(sim)
    assert list(key) == ["timestep", *list(fields)[1:]]
    assert key == {"timestep": 1e-3, **{k: v for k, v in fields.items() if k != "max_timestep"}}
