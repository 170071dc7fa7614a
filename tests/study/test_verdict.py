"""snakemj validate's verdicts: each block PASS or FAIL against its tolerances, exit status 1
on a failure, the same verdicts in --json, progress on stderr."""

import dataclasses
import io
import json
import math

import pytest

from conftest import FAST
from snakemj.cli import main
from snakemj.cli.validate import Progress
from snakemj.study import validate
from snakemj.study.validate import NormalForces, ValidationRow
from snakemj.study.verdict import (
    CONTACT_TOL,
    COULOMB_TOL,
    VISCOUS_TOL,
    Check,
    coulomb_verdict,
    viscous_verdict,
)


def viscous_row(*, viscous=1.0, contact=1.0, balance=1e-6, speed=1.0, friction="sliding"):
    """A row whose MuJoCo runs are ``viscous`` and ``contact`` times the analytic one."""
    return ValidationRow(friction=friction, alpha_deg=60, beta_deg=30, omega=5,
                         power={"mujoco-viscous": 10.0 * viscous, "mujoco-contact": 10.0 * contact,
                                "analytic": 10.0, "kinematic": 10.0},
                         speed={"mujoco-viscous": speed * viscous, "mujoco-contact": speed,
                                "analytic": speed, "kinematic": speed},
                         balance=balance)


def coulomb_row(*, ratio=1.0, status=None, steady_ratio=1.0, speed=1.0):
    labels = ("mujoco-coulomb", "analytic", "kinematic", "kinematic-steady")
    return ValidationRow(friction="rolling", alpha_deg=60, beta_deg=30, omega=5,
                         power={"mujoco-coulomb": 10.0 * ratio, "analytic": 10.0,
                                "kinematic": 10.0, "kinematic-steady": 10.0 * ratio / steady_ratio},
                         speed={k: speed for k in labels}, balance=1e-5,
                         status=status or {k: "ok" for k in labels})


WEIGHT = NormalForces(friction="sliding", mean=(1.0,) * 6, low=0.999, high=1.001, total=1.0)


def test_viscous_verdict_passes_within_and_fails_over_its_tolerances():
    ok = viscous_verdict([viscous_row(viscous=1 + 0.5 * VISCOUS_TOL),
                          viscous_row(contact=1 - 0.5 * CONTACT_TOL, friction="rolling")])
    assert ok.passed and ok.line().startswith("viscous: PASS, 5 checks")
    assert ok.worst.where == "sliding 60/30/5"  # 0.5 of its tolerance, the contact row's 0.5 too
    bad = viscous_verdict([viscous_row(), viscous_row(contact=1 + 2 * CONTACT_TOL, friction="rolling")])
    assert not bad.passed
    assert bad.line().startswith("viscous: FAIL, 1 of 5 checks over tolerance; worst "
                                 "mujoco-contact vs analytic power 2.00e-02 (tolerance 1e-02, "
                                 "rolling 60/30/5)")
    # A gait that does not move has no meaningful relative speed: not checked.
    assert viscous_verdict([viscous_row(speed=1e-3, viscous=1.5, contact=1.5, balance=0.0)]
                           ).checks[0].rows == 0
    assert not viscous_verdict([viscous_row(balance=math.nan)]).passed  # undefined: a failure


def test_a_check_over_no_rows_passes_and_an_undefined_value_fails():
    assert Check("x", math.nan, 1e-2, 0).passed
    assert not Check("x", math.nan, 1e-2, 3).passed and Check("x", math.nan, 1e-2, 3).margin == math.inf
    assert Check("x", 0.0, 0.0, 2).passed and not Check("x", 1.0, 0.0, 2).passed


def test_coulomb_verdict_covers_the_rows_left_out_and_the_normal_forces():
    not_steady = {"mujoco-coulomb": "ok", "analytic": "not_steady", "kinematic": "ok",
                  "kinematic-steady": "ok"}
    rows = [coulomb_row(ratio=1 + 0.5 * COULOMB_TOL), coulomb_row(ratio=1.01, status=not_steady)]
    ok = coulomb_verdict(rows, [WEIGHT])
    assert ok.passed and len(ok.checks) == 11, ok.line()
    names = {c.name: c for c in ok.checks}
    assert names["mujoco-coulomb vs analytic (steady) power"].rows == 1
    assert names["mujoco-coulomb vs analytic (not steady) power"].rows == 1
    # The left-out row still not steady after the longer run fails the block.
    still = dict(not_steady, **{"kinematic-steady": "not_steady"})
    assert not coulomb_verdict([coulomb_row(status=still)], [WEIGHT]).passed
    # A chain that does not carry its weight fails it.
    light = dataclasses.replace(WEIGHT, total=0.999)
    bad = coulomb_verdict(rows, [light])
    assert not bad.passed and "normal force / weight" in bad.line()


def _fake_cross_validation(rows):
    def fake(robot, *, progress=None, **options):
        for _ in range(validate.VISCOUS_RUNS):
            if progress is not None:
                progress("viscous", 1, validate.VISCOUS_RUNS)
        return rows
    return fake


@pytest.mark.parametrize("factor,status,verdict", [(1.0, 0, "PASS"), (1.1, 1, "FAIL")])
def test_the_command_exits_1_when_a_block_fails(monkeypatch, capsys, factor, status, verdict):
    rows = [viscous_row(), viscous_row(contact=factor, friction="rolling")]
    monkeypatch.setattr(validate, "cross_validation", _fake_cross_validation(rows))
    assert main(["validate", "--only", "viscous"]) == status
    captured = capsys.readouterr()
    closing = captured.out.strip().splitlines()[-1]
    assert closing.startswith(f"viscous: {verdict}, ")
    # Not a terminal: one progress line for the block, on stderr.
    assert captured.err.strip().splitlines() == [
        "validate: viscous block, the viscous law (MuJoCo's contact and viscous grounds vs "
        f"eq. 4): {validate.VISCOUS_RUNS} runs"]
    assert main(["validate", "--only", "viscous", "--json"]) == status
    out = json.loads(capsys.readouterr().out)
    assert out["passed"] is (status == 0) and out["viscous"]["verdict"]["line"] == closing


def test_the_dry_block_verdict_from_the_command(monkeypatch, capsys):
    rows = [coulomb_row(ratio=1.05)]
    monkeypatch.setattr(validate, "coulomb_validation", lambda robot, **o: rows)
    monkeypatch.setattr(validate, "normal_forces", lambda gait, robot: dataclasses.replace(
        WEIGHT, friction=robot.friction))
    monkeypatch.setattr(validate, "regularisation_study", lambda robot, gait: [])
    assert main(["validate", "--only", "coulomb", "--json"]) == 1
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"coulomb", "passed"} and not out["coulomb"]["verdict"]["passed"]
    assert "mujoco-coulomb vs analytic (steady) power 5.00e-02" in out["coulomb"]["verdict"]["line"]


def test_a_real_block_on_a_cheap_configuration_passes(monkeypatch, capsys):
    """One gait at the cheap test settings, through the command: the viscous block passes."""
    real = validate.cross_validation
    monkeypatch.setattr(validate, "cross_validation", lambda robot, **o: real(
        robot, gaits_deg=((30.0, 60.0, 3.0),), sim=FAST, **o))
    assert main(["validate", "--only", "viscous"]) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith("viscous: PASS, 5 checks")


def test_progress_is_a_bar_on_a_terminal():
    class Terminal(io.StringIO):
        def isatty(self):
            return True

    stream = Terminal()
    progress = Progress(stream)
    progress.start("viscous", 8)
    for _ in range(8):
        progress("viscous", 1, 8)
    progress.close()
    assert "8/8" in stream.getvalue() and "viscous" in stream.getvalue()
