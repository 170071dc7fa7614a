"""The compiled kernels (snakemj.physics.native) against their numpy twins, and how they are built."""

import os

import numpy as np
import pytest

from snakemj.engine import analytic_backend
from snakemj.params import Controller, Robot
from snakemj.physics import analytic, coulomb, native, orbit
from snakemj.physics.gait import joint_reference


def _kernel_or_skip():
    if native.available():
        return
    if os.environ.get("CI"):  # CI has gcc: a missing kernel there is a defect, not a skip
        pytest.fail("compiled kernels unavailable on CI")
    pytest.skip("no C compiler: snakemj uses the numpy kernels (slower)")


def _stage_grid(friction, S=64):
    """A, b on the stage grid of real gaits (a curled one, a fast one, a slow one)."""
    G = np.array([[np.radians(90), np.radians(6), 0.5], [np.radians(42), np.radians(24), 4.5],
                  [np.radians(30), np.radians(120), 2.0]])
    period = 2 * np.pi / G[:, 2]
    t = period[:, None] * np.arange(2 * S + 1)[None, :] / (2 * S)
    A, b = orbit.coefficients(G, Robot(friction=friction), t)
    return A, b, period / S


@pytest.mark.parametrize("friction", ["sliding", "rolling"])
def test_compiled_cycle_equals_the_numpy_cycle(friction):
    _kernel_or_skip()
    A, b, h = _stage_grid(friction)
    xi0 = np.random.default_rng(3).normal(scale=0.3, size=(len(h), 3))
    got = native.orbit_cycle(A, b, xi0, h)
    want = orbit._cycle_numpy(A, b, xi0, h)
    for g, w in zip(got, want):
        assert g.shape == w.shape
        np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-14)
    # Gaits are independent: the middle gait alone gives the same numbers, bit for bit.
    alone = native.orbit_cycle(A[1:2], b[1:2], xi0[1:2], h[1:2])
    for g, a in zip(got, alone):
        np.testing.assert_array_equal(g[1:2], a)


def _shape_rows(n, rows=200, seed=5):
    """The reference shape of random gaits at random times, and a lagging shape (B, n-1 each)."""
    rng = np.random.default_rng(seed)
    G = np.c_[rng.uniform(0.05, 1.6, rows), rng.uniform(0.1, 3.1, rows), rng.uniform(0.5, 10, rows)]
    ref = joint_reference(G, rng.uniform(0, 6, rows), n)
    lag = tuple(r - 0.1 * rng.normal(size=r.shape) * abs(r).max() for r in ref)
    return ref, lag


@pytest.mark.parametrize("friction", ["sliding", "rolling"])
@pytest.mark.parametrize("n", [2, 3, 6, 10])
def test_compiled_model_rows_equal_the_numpy_model(friction, n):
    """Coefficients and measurement of the perfect-tracking model: compiled == numpy to rounding."""
    _kernel_or_skip()
    robot = Robot(n_links=n, friction=friction)
    ch, k = analytic.chain_matrices(robot), analytic._constants(robot)
    z = np.random.default_rng(7).normal(scale=[1, 1, 1, 0.5, 2, 2], size=(200, 6))
    for shape in _shape_rows(n):
        b, A = native.kinematic_affine(shape, ch, k)
        b_np, A_np = analytic.kinematic_affine_numpy(shape, robot)
        np.testing.assert_allclose(b, b_np, rtol=1e-12, atol=1e-12 * np.abs(b_np).max())
        np.testing.assert_allclose(A, A_np, rtol=1e-12, atol=1e-12 * np.abs(A_np).max())
        z_dot, power, dissipated, torque = native.kinematic_rhs(z, shape, ch, k)
        z_np, out = analytic.kinematic_rhs_numpy(z, shape, robot)
        for got, want in ((z_dot, z_np), (power, out["power"]), (dissipated, out["dissipated"]),
                          (torque, out["torque"])):
            np.testing.assert_allclose(got, want, rtol=1e-11, atol=1e-12 * np.abs(want).max())
        # Rows are independent: row 3 alone gives the same bits as in the batch.
        alone = tuple(a[3:4] for a in shape)
        np.testing.assert_array_equal(native.kinematic_affine(alone, ch, k)[1], A[3:4])
        np.testing.assert_array_equal(native.kinematic_rhs(z[3:4], alone, ch, k)[1], power[3:4])


@pytest.mark.parametrize("friction", ["sliding", "rolling"])
@pytest.mark.parametrize("n", [2, 3, 6, 10])
def test_compiled_coulomb_model_equals_the_numpy_model(friction, n):
    """The Coulomb ground's perfect-tracking model: compiled == numpy to rounding, at slips
    from well inside the law's viscous core (1e-5 m/s against v_reg 1e-3 m/s) to the
    saturated law, and torsional friction when sliding."""
    _kernel_or_skip()
    robot = Robot(n_links=n, friction=friction)
    rng = np.random.default_rng(11)
    G = np.c_[rng.uniform(0.05, 1.6, 200), rng.uniform(0.1, 3.1, 200), rng.uniform(0.5, 5, 200)]
    t = rng.uniform(0, 6, 200)
    for size in (1.0, 1e-5):
        z = rng.normal(scale=[1, 1, 1, 0.5, 2, 2], size=(200, 6))
        z[:, 3:] *= size
        if size < 1:  # the links' own motion is the reference's: slow the gaits down too
            G[:, 2] = 1e-4
        z_np, out = coulomb.kinematic_rhs(t, z, G, robot)
        z_dot, got = coulomb.kinematic_rhs(t, z, G, robot, compiled=True)
        np.testing.assert_allclose(z_dot, z_np, rtol=1e-11, atol=1e-12 * np.abs(z_np).max())
        # Slow gaits' torques and power cancel to ~1e-12 of their terms: rounding is on the
        # scale of the terms, friction force (m g a link) times the lever and the speeds.
        force, lever = robot.mass * 9.81, robot.n_links * robot.half_length
        speed = np.abs(z[:, 4:6]).max() + lever * np.abs(z[:, 3]).max() \
            + lever * np.abs(G[:, 0] * G[:, 2]).max()
        scales = {"torque": force * lever, "power": force * speed,
                  "dissipated": force * robot.n_links * speed}
        for key, scale in scales.items():
            np.testing.assert_allclose(got[key], out[key], rtol=1e-11, atol=1e-12 * scale)
        # Rows are independent: row 3 alone gives the same bits as in the batch.
        alone = coulomb.kinematic_rhs(t[3:4], z[3:4], G[3:4], robot, compiled=True)[1]
        np.testing.assert_array_equal(alone["power"], got["power"][3:4])
    assert not np.array_equal(coulomb.kinematic_rhs(t, z, G, Robot(n_links=n, friction=friction,
                                                                    mu_n=0.4), compiled=True)[0],
                              z_dot)  # the law's coefficients reach the kernel


def test_a_chain_longer_than_the_kernels_take_falls_back_to_numpy():
    robot = Robot(n_links=native.MAX_LINKS + 1)
    shape, _ = _shape_rows(robot.n_links, rows=2)
    assert native.kinematic_affine(shape, analytic.chain_matrices(robot),
                                   analytic._constants(robot)) is None
    b, A = analytic.kinematic_affine(None, None, robot, shape)  # numpy answers instead
    np.testing.assert_array_equal(A, analytic.kinematic_affine_numpy(shape, robot)[1])


@pytest.mark.parametrize("friction", ["sliding", "rolling"])
def test_compiled_newton_equals_the_numpy_newton(friction):
    _kernel_or_skip()
    A, b, h = _stage_grid(friction)
    x0 = np.zeros((len(h), 3))
    got = native.orbit_newton(A, b, x0, h, tol=1e-9, light_below=1e-3, iterations=8)
    want = orbit._newton_numpy(A, b, x0, h, 1e-9, 1e-3, 8)
    np.testing.assert_allclose(got[0], want[0], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(got[2], want[2], rtol=1e-10, atol=1e-12)
    np.testing.assert_array_equal(got[3], want[3])  # the same full and light cycles
    assert np.all(got[1] < 1e-9) and np.all(want[1] < 1e-9)
    np.testing.assert_array_equal(x0, 0.0)  # the caller's start is not written


def test_light_cycles_find_the_same_orbit_with_fewer_full_cycles():
    """Checking a Newton step without the variational equation changes the orbit by < tol."""
    _kernel_or_skip()
    A, b, h = _stage_grid("sliding")
    x0 = np.zeros((len(h), 3))
    light = native.orbit_newton(A, b, x0, h, tol=1e-9, light_below=1e-3, iterations=8)
    newton = native.orbit_newton(A, b, x0, h, tol=1e-9, light_below=0.0, iterations=8)
    assert newton[3][:, 1].sum() == 0 and light[3][:, 1].sum() >= 1  # each form ran
    assert light[3][:, 0].sum() < newton[3][:, 0].sum()
    # Both closed within 1e-9; the slowest mode contracts by ~e^(-c_t T / m) per cycle,
    # so 1e-9 of closure is at most ~1e-8 of orbit.
    np.testing.assert_allclose(light[0], newton[0], rtol=0, atol=1e-7)


def test_a_nan_gait_stops_at_once_and_leaves_the_others():
    _kernel_or_skip()
    A, b, h = _stage_grid("rolling")
    A = A.copy()
    A[1, 5] = np.nan
    got = native.orbit_newton(A, b, np.zeros((3, 3)), h, tol=1e-9, light_below=1e-3, iterations=8)
    want = orbit._newton_numpy(A, b, np.zeros((3, 3)), h, 1e-9, 1e-3, 8)
    assert np.isnan(got[1][1]) and np.isnan(want[1][1])
    np.testing.assert_array_equal(got[3][1], [1, 0])
    np.testing.assert_allclose(got[0][[0, 2]], want[0][[0, 2]], rtol=1e-10, atol=1e-12)


def test_warm_start_does_not_depend_on_the_kernel(monkeypatch):
    _kernel_or_skip()
    G = np.array([[np.radians(60), np.radians(60), 1.0], [np.radians(12), np.radians(174), 5.0]])
    robot, controller = Robot(friction="rolling"), Controller()
    y_c, ratio_c = analytic_backend.warm_start(G, robot, controller)
    monkeypatch.setattr(native, "_library", lambda: None)  # every kernel falls back to numpy
    y_n, ratio_n = analytic_backend.warm_start(G, robot, controller)
    np.testing.assert_allclose(y_c, y_n, rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(ratio_c, ratio_n, rtol=1e-11)


def test_build_is_cached_and_a_broken_compiler_is_reported(tmp_path, monkeypatch):
    _kernel_or_skip()
    monkeypatch.setenv("SNAKEMJ_CACHE_DIR", str(tmp_path / "ok"))
    first = native.build()
    mtime = first.stat().st_mtime_ns
    assert native.build() == first and first.stat().st_mtime_ns == mtime  # not rebuilt
    assert not list(first.parent.glob("*.tmp"))  # nothing half-written left behind
    monkeypatch.setenv("SNAKEMJ_CACHE_DIR", str(tmp_path / "broken"))
    monkeypatch.setenv("CC", "false")  # a 'compiler' that always fails
    with pytest.raises(native.NativeUnavailable, match="false failed"):
        native.build()
    assert not list((tmp_path / "broken").glob("*"))


def test_native_can_be_switched_off(monkeypatch):
    monkeypatch.setenv("SNAKEMJ_NATIVE", "0")
    assert not native.enabled()
    monkeypatch.setenv("SNAKEMJ_NATIVE", "1")
    assert native.enabled()


def test_an_unwritable_cache_falls_back_to_a_private_temporary_folder(tmp_path, monkeypatch):
    _kernel_or_skip()
    blocker = tmp_path / "home-is-a-file"
    blocker.write_text("")
    monkeypatch.delenv("SNAKEMJ_CACHE_DIR", raising=False)
    monkeypatch.setattr(native, "cache_dir", lambda: blocker / "cache")  # mkdir fails
    monkeypatch.setattr(native.tempfile, "gettempdir", lambda: str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    lib = native.build()
    assert lib.parent == tmp_path / "tmp" / f"snakemj-{os.getuid()}"
    assert oct(lib.parent.stat().st_mode & 0o777) == oct(0o700)
    # A folder another user could write is never trusted.
    lib.parent.chmod(0o777)
    with pytest.raises(native.NativeUnavailable, match="not ours alone"):
        native.build()


def test_kernel_form_says_which_kernel_runs(monkeypatch):
    assert native.kernel_form() == ("compiled" if native.available() else "numpy")
    monkeypatch.setenv("SNAKEMJ_NATIVE", "0")
    native._library.cache_clear()
    try:
        assert native.kernel_form() == "numpy"
    finally:
        monkeypatch.delenv("SNAKEMJ_NATIVE")
        native._library.cache_clear()
