"""snakemj validate: the cross-validation rows and the table."""

import pytest

from conftest import FAST
from snakemj.cli import main
from snakemj.validate import LABELS, cross_validation, format_table, worst_case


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


@pytest.mark.slow
def test_validate_command_over_the_whole_bounds(capsys):
    """The README's table: 8 gaits over the bounds, both cases (about 4 minutes)."""
    assert main(["validate"]) == 0
    out = capsys.readouterr().out
    lines = [ln for ln in out.splitlines() if ln.startswith("worst")]
    assert len(lines) == 3
    viscous = float(lines[0].split("power ")[1].split(",")[0])
    contact = float(lines[1].split("power ")[1].split(",")[0])
    assert viscous < 1e-4 and contact < 1e-2
