"""Gait families: waveforms, the serpenoid inside each, symmetry, and their evaluation."""

import numpy as np
import pytest

from snakemj import Setup, evaluate
from snakemj.engine.evaluate import batch_plan
from snakemj.params import ParameterError
from snakemj.physics.families import FAMILIES, family, fourier_coefficients, half_wave_symmetric
from snakemj.physics.gait import as_gait_array, joint_reference

SERPENOIDS = np.array([[np.radians(45), np.radians(90), 2.0],
                       [np.radians(70), np.radians(30), 4.0],
                       [np.radians(20), np.radians(150), 0.7]])


@pytest.mark.parametrize("n", [2, 3, 6, 10])
@pytest.mark.parametrize("name", FAMILIES)
def test_every_family_holds_the_serpenoid(name, n):
    fam = family(name, n_links=n)
    params = fam.from_serpenoid(SERPENOIDS, n)
    assert params.shape == (3, fam.n_var)
    assert np.all(params >= fam.lower - 1e-12) and np.all(params <= fam.upper + 1e-12)
    t = np.linspace(0.0, 9.0, 37)[None, :].repeat(3, axis=0)
    want = joint_reference(SERPENOIDS, t, n)
    got = joint_reference(fam.waveforms(params, n), t, n)
    for a, b in zip(got, want):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-13)


@pytest.mark.parametrize("name", ["harmonic2", "fourier2", "fourier3", "taper", "harmonic"])
def test_reference_derivatives_are_those_of_phi(name):
    """phi' and phi'' of a random gait of each family against central differences."""
    n = 5
    fam = family(name, n_links=n)
    rng = np.random.default_rng(3)
    p = fam.lower + rng.random((4, fam.n_var)) * (fam.upper - fam.lower)
    w = fam.waveforms(p, n)
    t, h = rng.random((4, 1)) * 5.0, 1e-5
    phi, phi_dot, phi_ddot = joint_reference(w, t, n)
    plus, minus = joint_reference(w, t + h, n), joint_reference(w, t - h, n)
    np.testing.assert_allclose(phi_dot, (plus[0] - minus[0]) / (2 * h), atol=2e-6)
    np.testing.assert_allclose(phi_ddot, (plus[1] - minus[1]) / (2 * h), atol=2e-5)
    assert np.all(np.abs(phi) <= w[:, 0, None, None] + 1e-12)  # column 0 bounds |phi|


def test_half_wave_symmetry_follows_the_even_harmonics():
    n = 6
    t = np.linspace(0.0, 3.0, 11)[None, :].repeat(2, axis=0)
    for name in FAMILIES:
        fam = family(name, n_links=n)
        p = fam.lower + np.random.default_rng(1).random((2, fam.n_var)) * (fam.upper - fam.lower)
        w = fam.waveforms(p, n)
        T = 2 * np.pi / w[:, 2:3]
        mirrored = np.allclose(joint_reference(w, t + T / 2, n)[0], -joint_reference(w, t, n)[0],
                               atol=1e-12)
        assert fam.symmetric == mirrored == bool(half_wave_symmetric(w, n).all()), name


def test_taper_is_a_linear_envelope_from_head_to_tail():
    n = 6
    fam = family("taper", n_links=n)
    w = fam.waveforms([[np.radians(40), np.radians(60), 2.0, 0.5]], n)
    s, c = fourier_coefficients(w, n)
    amplitude = np.hypot(s, c)[0, 0]
    np.testing.assert_allclose(amplitude, np.radians(40) * np.linspace(0.5, 1.5, n - 1))


def test_added_harmonics_are_travelling_sine_and_cosine_terms():
    """harmonic2's phi_j against the formula written out, with every coefficient non-zero."""
    n = 5
    fam = family("harmonic2", n_links=n)
    assert fam.names == ("alpha", "beta", "omega", "s3", "c3", "s2", "c2")
    alpha, beta, omega, s3, c3, s2, c2 = 0.6, 0.9, 2.5, 0.11, -0.07, 0.05, 0.13
    t = np.array([[0.23, 1.9]])
    phi = joint_reference(fam.waveforms([[alpha, beta, omega, s3, c3, s2, c2]], n), t, n)[0][0]
    x = omega * t[0][:, None] + np.arange(n - 1) * beta  # (times, joints)
    want = (alpha * np.sin(x) + s3 * np.sin(3 * x) + c3 * np.cos(3 * x)
            + s2 * np.sin(2 * x) + c2 * np.cos(2 * x))
    np.testing.assert_allclose(phi, want, rtol=1e-13, atol=1e-15)


def test_fourier_coefficients_are_per_joint_sine_and_cosine():
    n = 3
    fam = family("fourier2", n_links=n)
    assert fam.names == ("omega", "s1_0", "c1_0", "s2_0", "c2_0", "s1_1", "c1_1", "s2_1", "c2_1")
    p = np.array([[2.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8]])
    t = np.array([[0.37]])
    phi = joint_reference(fam.waveforms(p, n), t, n)[0][0, 0]
    wt = 2.0 * 0.37
    want = [0.1 * np.sin(wt) + 0.2 * np.cos(wt) + 0.3 * np.sin(2 * wt) + 0.4 * np.cos(2 * wt),
            0.5 * np.sin(wt) + 0.6 * np.cos(wt) + 0.7 * np.sin(2 * wt) + 0.8 * np.cos(2 * wt)]
    np.testing.assert_allclose(phi, want, rtol=1e-14)


def test_malformed_family_gaits_are_refused():
    with pytest.raises(ParameterError, match="family must be one of"):
        family("sinusoid")
    with pytest.raises(ParameterError, match="5 parameters"):
        family("harmonic").check(np.zeros((2, 3)))
    with pytest.raises(ParameterError, match="omega must be > 0"):
        family("taper").check([[0.5, 1.0, 0.0, 0.1]])
    with pytest.raises(ParameterError, match="waveforms of a gait family"):
        as_gait_array(np.zeros((2, 4)))
    with pytest.raises(ParameterError, match="3 \\+ 2 K"):
        joint_reference(np.ones((1, 7)), 0.0, 6)


@pytest.mark.parametrize("backend,ground", [("kinematic", "viscous"), ("mujoco", "viscous"),
                                            ("analytic", "viscous"), ("kinematic", "coulomb"),
                                            ("mujoco", "coulomb")])
def test_the_restricted_fourier_family_gives_the_serpenoid_numbers(backend, ground):
    """fourier1 at a_j = alpha cos(j beta), b_j = alpha sin(j beta) is the serpenoid.

    The waveform differs from eq. 20 in the last bits only (a sum of products against one
    sine), so the results agree to rounding, not bit for bit.
    """
    setup = Setup(backend=backend, ground=ground)
    g = SERPENOIDS[:2]
    want = evaluate(g, setup=setup, nthread=1)
    fam = family("fourier1", n_links=setup.robot.n_links)
    got = evaluate(fam.from_serpenoid(g, 6), setup=setup, nthread=1, family=fam)
    np.testing.assert_allclose(got.power, want.power, rtol=1e-9)
    np.testing.assert_allclose(got.speed, want.speed, rtol=1e-9)
    assert list(got.status) == list(want.status) == ["ok", "ok"]
    assert got.family == "fourier1" and got.params.shape == (2, fam.n_var)


def test_a_serpenoid_family_call_is_the_plain_call():
    setup = Setup(backend="kinematic")
    a = evaluate(SERPENOIDS, setup=setup)
    b = evaluate(SERPENOIDS, setup=setup, family="serpenoid")
    assert b.params is None and b.family == "serpenoid"
    np.testing.assert_array_equal(a.power, b.power)


def _cartesian(amplitude_deg: float, phase: float) -> list[float]:
    """An added harmonic's (s, c) coefficients, rad, of its amplitude (deg) and phase (rad)."""
    a = np.radians(amplitude_deg)
    return [a * np.cos(phase), a * np.sin(phase)]


# 3rd harmonics of 10 and 20 deg, 2nd of 8 and 15 deg, at phases 0.5, -1, 0.3 and 1 rad.
HARMONIC2 = np.array([[np.radians(45), np.radians(90), 2.0, *_cartesian(10, 0.5),
                       *_cartesian(8, 0.3)],
                      [np.radians(60), np.radians(40), 3.0, *_cartesian(20, -1.0),
                       *_cartesian(15, 1.0)]])


def test_a_gait_without_the_mirror_symmetry_agrees_across_models():
    """MuJoCo and eq. 4 under the PD loop measure whole cycles; perfect tracking agrees.

    The second gait turns (heading rate -0.16 rad/s): every backend measures its chord from
    phase 0. The PD loop's lag moves power by about 0.2 % and speed by 0.1 % here, as it
    does the serpenoid.
    """
    kin = evaluate(HARMONIC2, backend="kinematic", family="harmonic2")
    muj = evaluate(HARMONIC2, backend="mujoco", ground="viscous", family="harmonic2", nthread=1)
    ana = evaluate(HARMONIC2, backend="analytic", family="harmonic2", nthread=1)
    assert list(muj.status) == list(ana.status) == ["ok", "ok"]
    np.testing.assert_array_equal(muj.cycles, [1.0, 1.0])  # one whole cycle measured
    np.testing.assert_allclose(muj.power, ana.power, rtol=5e-5)
    np.testing.assert_allclose(muj.speed, ana.speed, rtol=5e-5)
    np.testing.assert_allclose(muj.power, kin.power, rtol=3e-3)
    np.testing.assert_allclose(muj.speed, kin.speed, rtol=2e-3)
    np.testing.assert_allclose(muj.heading_rate, kin.heading_rate, rtol=1e-2, atol=1e-5)


def test_symmetric_and_other_gaits_are_batched_apart():
    """A gait's numbers do not depend on the company it is evaluated in."""
    n = 6
    fam = family("harmonic2", n_links=n)
    mixed = np.vstack([HARMONIC2, fam.from_serpenoid(SERPENOIDS[:1], n)])
    setup = Setup(backend="mujoco", ground="viscous")
    plan = batch_plan(fam.waveforms(mixed, n), setup.make_backend(), 256)
    assert sorted(map(len, plan)) == [1, 2]
    alone = evaluate(mixed[2:], setup=setup, family=fam, nthread=1)
    together = evaluate(mixed, setup=setup, family=fam, nthread=1)
    assert together.power[2] == alone.power[0] and together.speed[2] == alone.speed[0]


def test_family_results_table_has_the_family_columns():
    e = evaluate(HARMONIC2[:, :5], backend="kinematic", family="harmonic")
    frame = e.to_dataframe()
    assert list(frame.columns[:5]) == ["alpha_deg", "beta_deg", "omega_rad_s", "s3_deg",
                                       "c3_deg"]
    np.testing.assert_allclose(frame["s3_deg"], [10.0 * np.cos(0.5), 20.0 * np.cos(-1.0)])
    np.testing.assert_allclose(frame["c3_deg"], [10.0 * np.sin(0.5), 20.0 * np.sin(-1.0)])
    assert frame.attrs["family"] == "harmonic"
    assert e.record(0)["family"] == "harmonic"
