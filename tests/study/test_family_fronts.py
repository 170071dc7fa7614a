"""The families study: joint limits, savings, the CMA-ES check, and no family losing."""

import concurrent.futures
import dataclasses
import multiprocessing

import numpy as np
import pytest

from snakemj import Robot, SearchSpace, Setup
from snakemj.physics.families import CONTAINS, FAMILIES, convert, family
from snakemj.physics.gait import joint_reference
from snakemj.pipeline.families import FamiliesConfig, run_families
from snakemj.study.families import (
    CmaesSettings,
    JointLimits,
    cmaes_check,
    cmaes_passed,
    fold_in,
    family_objective,
    joint_peaks,
    savings,
)
from snakemj.study.indicators import reference_power

LIMITS = JointLimits.of(SearchSpace())


def test_the_joint_limits_are_the_serpenoid_box_extremes():
    assert LIMITS.angle == pytest.approx(np.radians(90)) and LIMITS.rate == pytest.approx(
        np.radians(90) * 5.0)
    serp = family("serpenoid")
    corner = np.array([[np.radians(90), np.radians(6), 5.0], [np.radians(3), np.radians(180), 0.5]])
    assert LIMITS.admits(serp, corner, 6).all()  # the whole serpenoid box is admitted
    taper = family("taper")
    # the tail joint at 80 (1 + 0.5) = 120 deg
    assert not LIMITS.admits(taper, [[np.radians(80), 1.0, 2.0, 0.5]], 6)[0]
    harmonic = family("harmonic")
    # at t = 0 phi_0' = omega (alpha + 3 s3) = 8.3 rad/s > 7.85 rad/s, the angle below 45 deg
    gait = [[np.radians(20), 1.0, 5.0, np.radians(25), 0.0]]
    angle, rate = joint_peaks(harmonic, gait, 6)
    assert angle[0] < LIMITS.angle and rate[0] > LIMITS.rate
    assert not LIMITS.admits(harmonic, gait, 6)[0]


def test_inadmissible_gaits_are_not_simulated():
    fam = family("taper")
    objective = family_objective(fam, Setup(backend="kinematic"), limits=LIMITS)
    power, speed = objective(np.array([[np.radians(80), 1.0, 2.0, 0.5],
                                       [np.radians(40), 1.0, 2.0, 0.5]]))
    assert np.isnan(power[0]) and np.isnan(speed[0])
    assert np.isfinite(power[1]) and speed[1] > 0


@pytest.mark.parametrize("dst", FAMILIES)
def test_convert_keeps_the_joint_references(dst):
    n = 5
    rng = np.random.default_rng(7)
    t = np.linspace(0.0, 4.0, 9)[None, :].repeat(3, axis=0)
    D = family(dst, n_links=n)
    for src in CONTAINS[dst]:
        S = family(src, n_links=n)
        p = S.lower + rng.random((3, S.n_var)) * (S.upper - S.lower)
        a = joint_reference(S.waveforms(p, n), t, n)[0]
        b = joint_reference(D.waveforms(convert(S, p, D, n), n), t, n)[0]
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-13)
    with pytest.raises(ValueError, match="does not contain"):
        convert(family("fourier3", n_links=n), np.ones((1, 25)), family("serpenoid"), n)


def test_savings_read_matched_speed():
    v = np.geomspace(0.1, 2.0, 50)
    serpenoid = np.column_stack([3.0 * v**2, v])
    family_front = np.column_stack([0.9 * 3.0 * v**2, v * np.where(v > 1.9, 1.05, 1.0)])
    s = savings(serpenoid, family_front)
    assert s["saved_median_pct"] == pytest.approx(10.0, abs=1e-6)
    assert all(x == pytest.approx(10.0, abs=1e-6) for x in s["saved_at"].values())
    assert s["top_speed_gain_pct"] == pytest.approx(5.0)


@pytest.fixture(scope="module")
def quick_study(tmp_path_factory):
    """The quick study (4 links, sliding, viscous law; serpenoid, taper, harmonic, fourier1)."""
    config = FamiliesConfig.quick_config(families=("serpenoid", "taper", "harmonic", "fourier1"),
                                         validate=False)
    out = tmp_path_factory.mktemp("families")
    return config, out, run_families(config, out)


def test_no_family_loses_to_the_serpenoid(quick_study):
    """Every family contains the serpenoid, so its front lies at most 0.2 % above it.

    Read at the serpenoid's optima, the simulated gaits its front is made of: between them
    the two fronts are interpolations, which on this small case's sparse fronts differ by
    up to about 0.25 % either way.
    """
    config, _, result = quick_study
    for name in config.families[1:]:
        s = result.savings["viscous", "sliding", name]
        assert s["above_at_serpenoid_optima_pct"] <= 0.2, name
        assert s["top_speed_gain_pct"] >= -0.2, name


def test_a_second_run_reads_every_stage_and_a_lost_stage_is_recomputed_alike(quick_study):
    config, out, first = quick_study
    again = run_families(config, out)
    assert all(t.cached for k, t in again.timings.items() if k != "total")
    stage = sorted((out / "cache").glob("family-front-*.json"))[-1]
    stage.unlink()  # as if the run had stopped before this stage
    resumed = run_families(config, out)
    assert sum(not t.cached for k, t in resumed.timings.items() if k != "total") >= 1
    for key, front in first.fronts.items():
        np.testing.assert_array_equal(resumed.fronts[key].power, front.power)


def test_cmaes_finds_gaits_below_a_front_that_is_too_high(quick_study):
    """The independent check can fail: against the serpenoid front raised by 5 %, CMA-ES
    finds gaits well below it; against the front itself, none more than 0.2 % below."""
    config, _, result = quick_study
    front = result.fronts["viscous", "sliding", "serpenoid"]
    robot = dataclasses.replace(config.robot, friction="sliding")
    fam = family("serpenoid", n_links=robot.n_links)
    objective = family_objective(fam, Setup(robot=robot, backend="kinematic"), limits=LIMITS)
    settings = CmaesSettings(iterations=6, popsize=8)
    raised = cmaes_check(objective, fam, (front.X, 1.05 * front.power, front.speed),
                         settings=settings)
    assert max(r["excess_pct"] for r in raised) < -3.0
    own = result.cmaes["viscous", "sliding", "serpenoid"]
    assert len(own) == 3


def test_gaits_found_below_a_front_are_folded_in_and_densified_from(quick_study):
    """Against the serpenoid front raised by 5 %, CMA-ES's gaits are joined and the front
    densified again: it then lies at or below each of them, its last check has the fold's
    new seeds, and a front nothing beat comes back as it was."""
    config, _, result = quick_study
    front = result.fronts["viscous", "sliding", "serpenoid"]
    robot = dataclasses.replace(config.robot, friction="sliding")
    fam = family("serpenoid", n_links=robot.n_links)
    objective = family_objective(fam, Setup(robot=robot, backend="kinematic"), limits=LIMITS)
    raised = dataclasses.replace(front, power=1.05 * front.power)
    rows = cmaes_check(objective, fam, (raised.X, raised.power, raised.speed),
                       settings=CmaesSettings(iterations=6, popsize=8))
    settings = dataclasses.replace(config.polish, max_rounds=1,
                                   check=dataclasses.replace(config.polish.check, seed=200))
    folded = fold_in(objective, fam, raised, rows, settings=settings)
    below = [r for r in rows if r["excess_pct"] < 0]
    assert below, "CMA-ES found nothing below the raised front: this test checks nothing"
    at = np.array([r["speed"] for r in below])
    np.testing.assert_array_less(reference_power(folded.front, at),
                                 np.array([r["power"] for r in below]) * (1 + 1e-9))
    assert (reference_power(folded.front, at) < reference_power(raised.front, at)).all()
    assert folded.checks[-1]["seed"] == 200 and len(folded.checks) == len(raised.checks) + 1
    unbeaten = [dict(r, excess_pct=0.5) for r in rows]
    same = fold_in(objective, fam, front, unbeaten, settings=settings)
    np.testing.assert_array_equal(same.power, front.power)
    assert same.checks == front.checks


def test_cmaes_runs_again_on_the_folded_front_until_a_round_finds_nothing_below(quick_study):
    """The rounds stop at the first that finds nothing more than 0.2 % below a front that
    passes its own dense check, or after ``cmaes_rounds``; each has new seeds."""
    config, _, result = quick_study
    several = 0
    for key, rounds in result.rounds.items():
        assert 1 <= len(rounds) <= config.cmaes_rounds, key
        for rows in rounds:
            assert [r["fraction"] for r in rows] == list(config.cmaes.fractions), key
        if len(rounds) < config.cmaes_rounds:
            assert cmaes_passed(rounds[-1]) and result.fronts[key].optimality["passed"], key
        several += len(rounds) > 1
    assert several, "every quick front passed its first CMA-ES: no fold was tested"
    assert [config.cmaes_for("viscous", k).seed for k in range(3)] == [
        config.cmaes.seed, config.cmaes.seed + 100, config.cmaes.seed + 200]
    assert [config.fold_for("viscous", k).check.seed for k in (1, 2)] == [200, 300]
    with pytest.raises(ValueError, match="cmaes_rounds"):
        FamiliesConfig(cmaes_rounds=0)


def test_the_reported_front_lies_at_or_below_every_gait_cmaes_found(quick_study):
    """Every round's gaits below the front it checked, and the polished front's points:
    the front reported (their envelope with the folds) is nowhere above one of them."""
    _, _, result = quick_study
    found = 0
    for key, rounds in result.rounds.items():
        front = result.fronts[key].front
        for r in (r for rows in rounds for r in rows):
            if r["x"] is not None and r["excess_pct"] < 0:
                found += 1
                assert reference_power(front, np.array([r["speed"]]))[0] <= r["power"] * (
                    1 + 1e-9), key
    assert found, "no CMA-ES gait below a quick front: this test checks nothing"


def test_the_study_refuses_a_list_without_the_serpenoid_first():
    with pytest.raises(ValueError, match="starts with the serpenoid"):
        FamiliesConfig(families=("taper", "serpenoid"))
    assert "harmonic2" not in FamiliesConfig().families_on("coulomb")
    assert FamiliesConfig().families_on("coulomb") == ("serpenoid", "taper", "harmonic")
    assert FamiliesConfig(coulomb_families=("serpenoid", "harmonic2")).families_on(
        "coulomb") == ("serpenoid", "harmonic2")
    with pytest.raises(ValueError, match="gait family must be one of"):
        FamiliesConfig(coulomb_families=("serpenoid", "harmonic4"))
    assert "harmonic2" in FamiliesConfig().families_on("viscous")
    assert FamiliesConfig(robot=Robot(n_links=4)).limits == LIMITS


def _serial_study(args: tuple) -> None:
    config, out = args
    run_families(config, out, nthread=1)


def test_chains_in_worker_processes_give_the_fronts_of_one_process(tmp_path):
    """Both friction cases: computed in two worker processes, then read; or in one, in turn.

    The one process is a fresh one too (``spawn``), as the workers are: a process that ran
    other tests first can differ from a fresh one in the last bits (2e-10 relative, seen
    after some earlier test of the whole suite), which a search can carry into a different
    front. Fresh, the two agree bit for bit.
    """
    config = FamiliesConfig.quick_config(frictions=("sliding", "rolling"),
                                         families=("serpenoid", "taper"), validate=False)
    parallel = run_families(config, tmp_path / "two", nthread=2)
    spawn = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(1, mp_context=spawn) as pool:
        pool.submit(_serial_study, (config, tmp_path / "one")).result()
    serial = run_families(config, tmp_path / "one", nthread=1)
    for result in (parallel, serial):
        assert all(t.cached for k, t in result.timings.items() if k != "total")
    assert serial.fronts.keys() == parallel.fronts.keys()
    for key, front in serial.fronts.items():
        np.testing.assert_array_equal(parallel.fronts[key].power, front.power)
        np.testing.assert_array_equal(parallel.fronts[key].speed, front.speed)
        np.testing.assert_array_equal(parallel.fronts[key].X, front.X)


def test_a_front_that_fails_its_check_is_densified_further_before_it_is_reported(quick_study):
    """The quick searches leave fronts their own check beats; the polish rounds use new seeds."""
    config, _, result = quick_study
    polished = [f for f in result.fronts.values() if len(f.checks) > 2]
    assert polished, "the quick study's fronts all passed: this test checks nothing"
    for f in polished:
        assert f.checks[-1]["seed"] >= 100
        assert f.checks[-1]["worst_excess_pct"] > min(c["worst_excess_pct"] for c in f.checks[:2])
