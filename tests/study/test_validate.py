"""snakemj validate: the cross-validation rows and the table."""

import pytest

from conftest import FAST
from snakemj.cli import main
from snakemj.params import Gait, Robot
from snakemj.study.validate import (
    LABELS,
    ValidationRow,
    cross_validation,
    format_coulomb_table,
    format_table,
    normal_forces,
    worst_case,
)


def test_cross_validation_rows_and_table():
    rows = cross_validation(gaits_deg=((30.0, 60.0, 3.0),), sim=FAST)
    assert [r.friction for r in rows] == ["sliding", "rolling"]
    for r in rows:
        assert set(r.power) == set(LABELS) == set(r.speed)
        assert abs(r.rel("mujoco-viscous", "analytic", "power")) < 2e-4
        assert abs(r.rel("mujoco-contact", "analytic", "speed")) < 1e-2
        assert r.balance < 5e-4
    table = format_table(rows)
    assert table.count("\n") == 3 and "| sliding | 30 | 60 | 3 |" in table
    w = worst_case(rows, "mujoco-viscous", "analytic")
    assert w["rows"] == 2 and w["power"] < 2e-4


def test_a_run_that_is_not_steady_is_left_out_of_the_worst_case():
    """A run off its orbit has no steady value: its row counts as unsteady, not as agreement."""
    def row(speed, status):
        return ValidationRow(friction="sliding", alpha_deg=60, beta_deg=30, omega=5,
                             power={"mujoco-coulomb": 10.0, "analytic": 10.1, "kinematic": 10.1},
                             speed={"mujoco-coulomb": speed, "analytic": 1.0, "kinematic": 1.0},
                             balance=0.0, status=status)

    steady = {"mujoco-coulomb": "ok", "analytic": "ok", "kinematic": "ok"}
    rows = [row(0.99, steady), row(0.5, {**steady, "analytic": "not_steady"})]
    w = worst_case(rows, "mujoco-coulomb", "analytic")
    assert (w["rows"], w["unsteady"]) == (1, 1)
    assert w["speed"] == pytest.approx(0.01)
    assert w["power"] == pytest.approx(0.1 / 10.1)
    assert w["unsteady_speed"] == pytest.approx(0.5)  # reported, not hidden
    table = format_coulomb_table(rows)
    assert table.splitlines()[2].endswith("| - |") and table.splitlines()[3].endswith(
        "| analytic |")


@pytest.mark.slow
def test_validate_command_over_the_whole_bounds(capsys):
    """The docs' tables: 8 gaits over the bounds, both cases, both blocks (about 15 minutes)."""
    assert main(["validate"]) == 0
    out = capsys.readouterr().out
    assert "\nviscous: PASS, " in out and "\ncoulomb: PASS, " in out
    lines = [ln for ln in out.splitlines() if ln.startswith("worst")]
    assert len(lines) == 6

    def worst(line: str, what: str) -> float:  # over the steady gaits: the line's last figure
        return float(line.rsplit(f"{what} ", 1)[1].split(",")[0])

    def unsteady(line: str, what: str) -> float:  # over the rows left out, where there are any
        part = line.split("the largest there: ")
        if len(part) == 1:
            return 0.0
        return float(part[1].split(f"{what} ")[1].split(",")[0].split(")")[0])

    assert worst(lines[0], "power") < 1e-4 and worst(lines[1], "power") < 1e-2
    # MuJoCo's Coulomb contacts against the analytic Coulomb model, both within the 2 % target over the
    # steady gaits (measured 0.040 % and 1.6 %: the friction damping's lag, which
    # scripts/probe_coulomb_gap.py measures). Of the rows left out, sliding 60/30/5 is compared with
    # an analytic run still relaxing (3.9 % in speed), hence the looser bound there; against
    # the perfect-tracking model run to its steady state (56.5 cycles for that gait) the rows
    # left out are within the target too (measured 0.56 % and 1.4 %).
    assert worst(lines[3], "power") < 0.02 and worst(lines[3], "speed") < 0.02
    assert unsteady(lines[3], "power") < 0.02 and unsteady(lines[3], "speed") < 0.05
    assert "gaits left out above: " in lines[5] and "still not steady" not in lines[5]
    assert worst(lines[5], "power") < 0.02 and worst(lines[5], "speed") < 0.02
    assert out.count("normal force per link") == 2 and out.count("regularisation") == 8


def test_normal_forces_carry_the_weight_of_each_link():
    """On the coulomb ground every link rests on the floor: its mean normal force is m g."""
    for friction in ("sliding", "rolling"):
        nf = normal_forces(Gait.from_degrees(30.0, 60.0, 2.0), Robot(friction=friction),
                           seconds=2.0)
        assert nf.total == pytest.approx(1.0, abs=1e-5)  # the chain's weight, all of it
        assert all(abs(m - 1.0) < 1e-3 for m in nf.mean)  # each link its own
        assert 0.99 < nf.low <= nf.high < 1.01  # and never far from it (no hopping)


def test_validate_json_is_strict(monkeypatch, capsys):
    """A value that is undefined (NaN) prints as null, and the output parses as strict JSON."""
    import dataclasses
    import json

    import snakemj.study.validate as validate

    real = validate.cross_validation

    def one_gait(robot, **options):
        rows = real(robot, gaits_deg=((30.0, 60.0, 3.0),), sim=FAST, **options)
        return [dataclasses.replace(rows[0], balance=float("nan"))] + rows[1:]

    monkeypatch.setattr(validate, "cross_validation", one_gait)
    assert main(["validate", "--json", "--only", "viscous"]) == 1  # an undefined balance fails
    out = json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(c))
    rows = out["viscous"]["rows"]
    assert rows[0]["balance"] is None and rows[1]["balance"] < 5e-4
    assert set(rows[0]["power"]) == set(LABELS)
    assert out["passed"] is False and out["viscous"]["verdict"]["passed"] is False


def test_an_unsteady_perfect_tracking_run_is_run_again_until_steady():
    """The Coulomb block's ``kinematic-steady``: only the gaits whose run was not steady are run
    again, for longer, and their steady values replace the unsteady ones."""
    import dataclasses

    import numpy as np

    from snakemj.engine.evaluate import evaluate
    from snakemj.params import Simulation
    from snakemj.study import validate

    robot = Robot(n_links=3, mu_t=0.1, mu_n=1.0)
    gaits = [Gait.from_degrees(30.0, 60.0, 5.0), Gait.from_degrees(20.0, 90.0, 4.0)]
    sim = Simulation()
    plain = evaluate(gaits, robot, backend="kinematic", ground="coulomb", sim=sim)
    assert list(plain.status) == ["ok", "ok"]
    marked = dataclasses.replace(plain, power=plain.power + 1.0,
                                 status=np.array(["ok", "not_steady"]))
    again = validate._steady_kinematic(robot, sim, marked)
    assert list(again.status) == ["ok", "ok"]
    np.testing.assert_array_equal(again.gaits, plain.gaits)  # in the batch's order
    assert again.power[0] == plain.power[0] + 1.0  # a steady run is kept as it is
    np.testing.assert_allclose(again.power[1], plain.power[1], rtol=1e-4)  # the other redone
    assert validate._steady_kinematic(robot, sim, plain) is plain
