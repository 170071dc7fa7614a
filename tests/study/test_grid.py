"""Tests of snakemj.study.grid: the report's grid, the stored dataset, reuse, resume, known front."""

from __future__ import annotations

import json

import numpy as np
import pytest

import snakemj.study.grid as grid_module
from conftest import CountingBatches
from snakemj.engine.evaluate import evaluate
from snakemj.study.grid import GridSpec, compute_grid, known_front, load_grid
from snakemj.params import ParameterError, Robot, SearchSpace, Simulation

# 4 x 4 x 4 = 64 gaits over the full alpha and beta bounds, fast frequencies only.
TINY = GridSpec(alpha_step_deg=29.0, beta_step_deg=58.0, omega_step=0.25,
                space=SearchSpace(omega=(4.25, 5.0)))
SHORT = Simulation(settle_time=0.1, min_cycles=1, max_cycles=1)  # cheap MuJoCo measurement




def test_report_grid_is_30_by_30_by_10() -> None:
    spec = GridSpec()
    assert spec.shape == (30, 30, 10) and spec.size == 9000
    a, b, w = spec.axes_deg
    assert (a[0], a[-1], b[0], b[-1], w[0], w[-1]) == (3, 90, 6, 180, 0.5, 5)
    np.testing.assert_allclose(np.diff(a), 3.0)
    G = spec.gaits()
    assert G.shape == (9000, 3)
    # C order of (na, nb, nw): omega varies fastest.
    np.testing.assert_allclose(G[:10, 2], w)
    np.testing.assert_allclose(np.degrees(G[::300, 0]), a)
    assert spec.extent == SearchSpace()


def test_coarse_grid_stays_inside_bounds() -> None:
    spec = GridSpec(alpha_step_deg=9.0, beta_step_deg=18.0, omega_step=1.5)
    a, b, w = spec.axes_deg
    assert spec.shape == (10, 10, 4)
    assert a[-1] == 84 and b[-1] == 168 and w[-1] == 5.0
    assert spec.extent.alpha_deg == (3.0, 84.0)


@pytest.mark.parametrize("kwargs", [{"alpha_step_deg": 0.0}, {"beta_step_deg": -6.0},
                                    {"omega_step": float("nan")}, {"omega_step": 2.0}])
def test_invalid_grid_spec_raises(kwargs) -> None:
    with pytest.raises(ParameterError):
        GridSpec(**kwargs)


def test_dataset_matches_direct_evaluation_and_metadata(tmp_path) -> None:
    data = compute_grid(TINY, Robot(), cache_dir=tmp_path, backend="kinematic", chunk_size=20)
    assert data.complete and data.power.shape == TINY.shape
    direct = evaluate(TINY.gaits(), Robot(), backend="kinematic")
    np.testing.assert_allclose(data.power.ravel(), direct.power, rtol=1e-12)
    np.testing.assert_allclose(data.speed.ravel(), direct.speed, rtol=1e-12)
    np.testing.assert_array_equal(data.status.ravel(), direct.status)
    meta = json.loads(data.path.with_suffix(".json").read_text())
    assert meta["complete"] and meta["n_done"] == 64
    for key in ("grid", "backend", "ground", "friction", "robot", "controller", "simulation"):
        assert key in meta["settings"]
    assert meta["settings"]["robot"]["c_n"] == 10.0
    assert {"snakemj", "mujoco", "numpy", "pymoo"} <= set(meta["versions"])
    reread = load_grid(data.path)
    np.testing.assert_array_equal(reread.power, data.power)
    np.testing.assert_array_equal(np.asarray(reread.spec.axes[0]), TINY.axes[0])


def test_stored_grid_is_reused_without_evaluating(tmp_path, monkeypatch) -> None:
    first = compute_grid(TINY, Robot(), cache_dir=tmp_path, backend="kinematic")
    counter = CountingBatches()
    monkeypatch.setattr(grid_module, "evaluate_batches", counter)
    again = compute_grid(TINY, Robot(), cache_dir=tmp_path, backend="kinematic")
    assert counter.batches == 0
    np.testing.assert_array_equal(again.power, first.power)


def test_interrupted_grid_resumes_without_recomputing(tmp_path, monkeypatch) -> None:
    def interrupt(n: int) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        compute_grid(TINY, Robot(), cache_dir=tmp_path, backend="kinematic", chunk_size=16,
                     progress=interrupt)
    partial = load_grid(next(tmp_path.glob("grid-*.npz")))
    assert partial.done.sum() == 16 and not partial.complete
    assert np.all(np.isnan(partial.power[~partial.done]))
    assert not list(tmp_path.glob(".*.tmp"))  # no temporary file left behind

    counter = CountingBatches()
    monkeypatch.setattr(grid_module, "evaluate_batches", counter)
    seen: list[int] = []
    data = compute_grid(TINY, Robot(), cache_dir=tmp_path, backend="kinematic", chunk_size=16,
                        progress=seen.append)
    assert counter.gaits == 64 - 16 and counter.batches == 3
    assert seen[0] == 16 and sum(seen) == 64  # the stored part is reported first
    direct = evaluate(TINY.gaits(), Robot(), backend="kinematic")
    np.testing.assert_allclose(data.power.ravel(), direct.power, rtol=1e-12)


@pytest.mark.parametrize("robot, spec", [
    (Robot(c_t=0.2), TINY),
    (Robot(friction="rolling"), TINY),
    (Robot(), GridSpec(alpha_step_deg=29.0, beta_step_deg=58.0, omega_step=0.25,
                       space=SearchSpace(omega=(4.0, 4.75)))),
])
def test_changed_settings_are_recomputed(tmp_path, monkeypatch, robot, spec) -> None:
    compute_grid(TINY, Robot(), cache_dir=tmp_path, backend="kinematic")
    counter = CountingBatches()
    monkeypatch.setattr(grid_module, "evaluate_batches", counter)
    compute_grid(spec, robot, cache_dir=tmp_path, backend="kinematic")
    assert counter.gaits == spec.size


def test_simulation_and_controller_settings_change_the_key() -> None:
    def key(**kw):
        options = {"backend": "mujoco", "ground": "contact",
                   "controller": grid_module.Controller(), "sim": Simulation(), **kw}
        return grid_module.settings_key(grid_module.settings_dict(TINY, Robot(), **options))

    base = key()
    assert key(sim=Simulation(settle_time=0.2)) != base
    assert key(controller=grid_module.Controller(kp=1e4)) != base
    assert key(ground="viscous") != base
    assert key() == base


def test_equivalent_settings_share_a_dataset() -> None:
    kin = [grid_module.settings_dict(TINY, Robot(), backend="kinematic", ground=g,
                                     controller=grid_module.Controller(kp=kp), sim=Simulation())
           for g, kp in (("contact", 1e5), ("viscous", 1e3))]
    assert grid_module.settings_key(kin[0]) == grid_module.settings_key(kin[1])


def test_known_front_is_non_dominated_set(tmp_path) -> None:
    data = compute_grid(TINY, Robot(), cache_dir=tmp_path, backend="kinematic")
    front = known_front(data)
    P, V = data.power.ravel(), data.speed.ravel()
    assert len(front.power) >= 2 and np.all(np.diff(front.speed) > 0)
    for p, v in front.front:
        assert not np.any((P <= p) & (V >= v) & ((P < p) | (V > v)))
    # Every grid gait is dominated by (or equal to) some front point.
    dominated = np.any((front.power[None] <= P[:, None]) & (front.speed[None] >= V[:, None]),
                       axis=1)
    assert dominated[np.isfinite(P)].all()


def test_mujoco_grid_chunks_match_one_batch(tmp_path) -> None:
    """The MuJoCo backend on a tiny grid: chunked results equal one direct batch."""
    data = compute_grid(TINY, Robot(), cache_dir=tmp_path, backend="mujoco", ground="contact",
                        sim=SHORT, chunk_size=24)
    assert data.complete and data.counts().get("unstable", 0) == 0
    direct = evaluate(TINY.gaits()[::7], Robot(), backend="mujoco", ground="contact", sim=SHORT)
    np.testing.assert_allclose(data.power.ravel()[::7], direct.power, rtol=1e-9)
    np.testing.assert_allclose(data.speed.ravel()[::7], direct.speed, rtol=1e-9)
    front = known_front(data)
    assert np.all(front.power > 0) and np.all(np.isfinite(front.speed))
    assert data.metadata["settings"]["ground"] == "contact"


def _report_grid_settings() -> dict:
    from snakemj.params import Controller

    return grid_module.settings_dict(GridSpec(), Robot(), backend="mujoco", ground="contact",
                                     controller=Controller(), sim=Simulation())


def test_compiled_kernel_keeps_the_stored_key(monkeypatch) -> None:
    """Results of the compiled kernel keep their key; the numpy kernel's differ in the last bits.

    c5d1a6067cdd is the key of the report's sliding grid (MuJoCo, contact ground, default
    robot, controller and simulation) under which the stored reproductions were computed
    with the compiled kernel; any change of the settings dict would orphan them.
    """
    monkeypatch.setattr(grid_module.native, "kernel_form", lambda: "compiled")
    compiled = _report_grid_settings()
    assert "kernel" not in compiled
    assert grid_module.settings_key(compiled) == "c5d1a6067cdd"
    monkeypatch.setattr(grid_module.native, "kernel_form", lambda: "numpy")
    numpy_form = _report_grid_settings()
    assert numpy_form == {**compiled, "kernel": "numpy"}
    assert grid_module.settings_key(numpy_form) != "c5d1a6067cdd"


def test_grid_metadata_records_the_kernel_form(tmp_path) -> None:
    data = compute_grid(TINY, cache_dir=tmp_path, backend="kinematic")
    meta = json.loads(data.path.with_suffix(".json").read_text())
    assert meta["kernel"] == grid_module.native.kernel_form()
