"""Pinned results: power, speed and status of fixed gaits on every backend and ground.

Each case is two 4-link gaits (30 deg / 60 deg / 2 rad/s and 45 deg / 120 deg / 4 rad/s)
scored by :func:`snakemj.engine.evaluate.evaluate` on one backend and ground, in one
friction case, under one of the measurements in :data:`SIMS`. The numbers were computed
by the code as it stands; a refactoring must leave them where they are. A change that
moves them on purpose changes the results users have stored, so it bumps the revision
that keys them (``RESULTS_REVISION``, or ``COULOMB_REVISION`` for the ``coulomb`` ground
(``COULOMB_TRACKING_REVISION`` with perfect tracking),
in snakemj/engine/evaluate.py) and pins the new numbers here.
"""

import numpy as np
import pytest

from snakemj.engine.evaluate import evaluate
from snakemj.params import Robot, Simulation

RTOL = 1e-9  # the kernels' two forms (compiled, numpy) agree far closer than this
GAITS = np.array([[np.radians(30.0), np.radians(60.0), 2.0],
                  [np.radians(45.0), np.radians(120.0), 4.0]])  # alpha rad, beta rad, omega rad/s
SIMS = {
    "warm": Simulation(),
    "cold": Simulation(warm_start=False),
    "cycle": Simulation(window="cycle", min_cycles=1.0, max_cycles=2.0),
    "tight": Simulation(steady_rtol=1e-9, max_cycles=1.0),  # stops short of steady state
}
# (backend, ground, friction, measurement): ((power W, speed m/s, status) per gait)
PINNED = {
    ('mujoco', 'contact', 'sliding', 'warm'): (
        (10.412946981542582, 2.0209830528941852, 'ok'),
        (23.899525980474625, 1.810382956708499, 'ok')),
    ('mujoco', 'viscous', 'sliding', 'warm'): (
        (10.412959068814295, 2.0209844621114024, 'ok'),
        (23.89959250273981, 1.8103885813366682, 'ok')),
    ('mujoco', 'coulomb', 'sliding', 'warm'): (
        (4.960343782152795, 0.18752857761339908, 'ok'),
        (7.4401490782925475, 0.3309556325498158, 'ok')),
    ('analytic', 'viscous', 'sliding', 'warm'): (
        (10.412978294556082, 2.0209846400647082, 'ok'),
        (23.9002811030874, 1.810388834575075, 'ok')),
    ('analytic', 'coulomb', 'sliding', 'warm'): (
        (4.9603975488336625, 0.18752810500266004, 'ok'),
        (7.4430327618371885, 0.3309366566598692, 'ok')),
    ('kinematic', 'viscous', 'sliding', 'warm'): (
        (10.411278841425192, 2.0208932228744705, 'ok'),
        (23.89715702707545, 1.8101423305512319, 'ok')),
    ('kinematic', 'coulomb', 'sliding', 'warm'): (
        (4.960192245176385, 0.18752204423829663, 'ok'),
        (7.442634983719879, 0.3309271377096418, 'ok')),
    ('mujoco', 'contact', 'rolling', 'warm'): (
        (4.269984108317478, 2.12290727094104, 'ok'),
        (1.9601540903855177, 1.7832634017343165, 'ok')),
    ('mujoco', 'viscous', 'rolling', 'warm'): (
        (4.2699960641802726, 2.1229087472433292, 'ok'),
        (1.9602190286571457, 1.7832690283192147, 'ok')),
    ('mujoco', 'coulomb', 'rolling', 'warm'): (
        (3.9619303810415127, 0.1408963299046842, 'ok'),
        (4.225094181420295, 0.2538000519762825, 'ok')),
    ('analytic', 'viscous', 'rolling', 'warm'): (
        (4.269998365681539, 2.1229088233165516, 'ok'),
        (1.960346600545675, 1.7832690438187382, 'ok')),
    ('analytic', 'coulomb', 'rolling', 'warm'): (
        (3.9619877513994854, 0.14089756973404888, 'ok'),
        (4.226015108200128, 0.25380960706533484, 'ok')),
    ('kinematic', 'viscous', 'rolling', 'warm'): (
        (4.269218616387742, 2.122797002052733, 'ok'),
        (1.9597170836029816, 1.7830350477921746, 'ok')),
    ('kinematic', 'coulomb', 'rolling', 'warm'): (
        (3.9617775302975557, 0.14088847349571146, 'ok'),
        (4.225538222352919, 0.25380142235390285, 'ok')),
    ('mujoco', 'contact', 'sliding', 'cold'): (
        (10.414534784358878, 2.0205615264581187, 'not_steady'),
        (23.899937893975867, 1.8101549593190212, 'ok')),
    ('mujoco', 'coulomb', 'sliding', 'cold'): (
        (4.9603405263255675, 0.1875275859690701, 'ok'),
        (7.440531083394559, 0.3305971546984526, 'not_steady')),
    ('analytic', 'viscous', 'sliding', 'cold'): (
        (10.414554875929596, 2.0205697179645816, 'not_steady'),
        (23.901242239046752, 1.8101717275708789, 'ok')),
    ('analytic', 'coulomb', 'sliding', 'cold'): (
        (4.960396110484782, 0.1875285814084144, 'ok'),
        (7.443419871039482, 0.33060468434745227, 'not_steady')),
    ('mujoco', 'viscous', 'sliding', 'cycle'): (
        (10.412959224825235, 2.0209843821989995, 'ok'),
        (23.8995952055959, 1.8103883288686444, 'ok')),
    ('mujoco', 'contact', 'rolling', 'tight'): (
        (4.26999721387272, 2.1229036693487244, 'not_steady'),
        (1.9601923320777548, 1.7832583376810605, 'not_steady')),
}


@pytest.mark.parametrize("backend,ground,friction,measurement", list(PINNED))
def test_results_have_not_moved(backend, ground, friction, measurement):
    result = evaluate(GAITS, Robot(n_links=4, friction=friction), backend=backend,
                      ground=ground, sim=SIMS[measurement], nthread=1)
    revision = ("RESULTS_REVISION" if ground != "coulomb" else "COULOMB_TRACKING_REVISION"
                if backend == "kinematic" else "COULOMB_REVISION")
    got = [(float(p), float(v), str(s))
           for p, v, s in zip(result.power, result.speed, result.status)]
    want = PINNED[backend, ground, friction, measurement]
    moved = [f"  gait {i}: (power, speed, status) {g} -> expected {w}"
             for i, (g, w) in enumerate(zip(got, want))
             if g[2] != w[2] or not np.allclose(g[:2], w[:2], rtol=RTOL, atol=0.0)]
    assert not moved, (
        f"results moved on backend {backend!r}, ground {ground!r}, {friction}, "
        f"{measurement} measurement:\n" + "\n".join(moved) + "\n"
        f"A change that moves results must bump {revision} in snakemj/engine/evaluate.py "
        "(stored results are keyed by it) and pin the new numbers here.")
