"""The engine's stage timings: a collector changes no number and accounts for the call."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from snakemj.engine import mujoco_backend
from snakemj.engine.backends import MujocoCoulomb
from snakemj.engine.evaluate import evaluate, evaluate_batch
from snakemj.engine.evaluation import FIELDS
from snakemj.engine.setup import Setup
from snakemj.engine.timings import Timings, stage
from snakemj.params import ParameterError, Simulation
from snakemj.physics import native

GAITS = np.array([[0.5, 1.0, 2.0], [0.4, 0.9, 3.0], [0.7, 1.4, 4.0]])
CHEAP = Simulation(settle_time=0.5, max_cycles=1)


def _same(a, b) -> bool:
    return all(np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True) for f in FIELDS) \
        and np.array_equal(a.status, b.status)


@pytest.mark.parametrize("nthread", [1, 2])
@pytest.mark.parametrize("ground", ["viscous", "contact"])
def test_mujoco_results_equal_with_a_collector(ground, nthread):
    plain = evaluate(GAITS, ground=ground, sim=CHEAP, nthread=nthread)
    timings = Timings()
    timed = evaluate(GAITS, ground=ground, sim=CHEAP, nthread=nthread, timings=timings)
    assert _same(plain, timed)
    for name in ("start", "run", "initial state", "reference", "rollout", "meter sums",
                 "meter boundaries"):
        assert timings.stages[name].calls >= 1, name
    # Every gait settles and measures a half cycle at least, in the steps of its plan.
    (plan,) = timings.plans
    assert len(plan.gaits) == len(GAITS) and np.all(plan.dt > 0)
    assert timings.counts["rollout steps"] >= int((plan.settle + plan.half).sum())


def test_one_thread_runs_every_stage_in_the_callers_thread():
    timings = Timings()
    evaluate(GAITS, ground="viscous", sim=CHEAP, nthread=1, timings=timings)
    me = threading.get_ident()
    assert all(s.threads == {me} for s in timings.stages.values())
    run = timings.stages["run"]
    inner = sum(timings.cpu(k) for k in ("initial state", "reference", "rollout",
                                          "meter sums", "meter boundaries"))
    assert 0 < inner <= run.cpu_s * 1.01 + 1e-4


@pytest.mark.parametrize("backend", ["analytic", "kinematic"])
def test_other_backends_equal_with_a_collector(backend):
    timings = Timings()
    assert _same(evaluate(GAITS, backend=backend, sim=CHEAP),
                 evaluate(GAITS, backend=backend, sim=CHEAP, timings=timings))
    assert timings.stages["periodic orbit"].calls >= 1 and not timings.plans


def test_coulomb_counts_the_orbit_search():
    timings = Timings()
    assert _same(evaluate(GAITS[:2], ground="coulomb", nthread=1),
                 evaluate(GAITS[:2], ground="coulomb", nthread=1, timings=timings))
    assert timings.counts["orbit half cycles"] >= 2  # at least one metered half per gait


def test_no_collector_no_record():
    with stage("run"):
        pass  # no collector: nothing to fill, nothing raised
    timings = Timings()
    evaluate(GAITS[:1], backend="kinematic", timings=timings)
    before = {k: v.calls for k, v in timings.stages.items()}
    evaluate(GAITS[:1], backend="kinematic")
    assert {k: v.calls for k, v in timings.stages.items()} == before


def test_evaluate_batch_runs_a_subclass_and_refuses_another_class():
    setup = Setup(ground="coulomb")

    class Unmetered(MujocoCoulomb):
        def run(self, gaits, start, *, nthread):
            s = self.setup
            out = mujoco_backend.simulate(gaits, start.state, s.robot, ground=self.ground,
                                          controller=s.controller, sim=s.sim, nthread=1,
                                          max_dt=start.max_dt,
                                          orbit_jacobian=start.orbit_jacobian,
                                          metered_search=False)
            out["unstable"] = out["unstable"] | out["failed"]
            return out

    same = evaluate_batch(GAITS[:1], setup=setup, step_control=False,
                          backend=MujocoCoulomb(setup))
    assert _same(same, evaluate_batch(GAITS[:1], setup=setup, step_control=False))
    other = evaluate_batch(GAITS[:1], setup=setup, step_control=False, backend=Unmetered(setup))
    assert other.status[0] == "ok"
    assert abs(other.power[0] / same.power[0] - 1) < 1e-2  # the same orbit, measured apart
    with pytest.raises(ParameterError, match="MujocoCoulomb"):
        evaluate_batch(GAITS[:1], setup=Setup(), backend=MujocoCoulomb(setup))


def test_numpy_kernels_block_switches_the_form():
    with native.numpy_kernels():
        assert native.kernel_form() == "numpy"
        inside = evaluate(GAITS, backend="kinematic")
    assert native.kernel_form() in ("compiled", "numpy")
    if native.available():
        outside = evaluate(GAITS, backend="kinematic")
        assert np.allclose(inside.power, outside.power, rtol=1e-12)
