"""Many gaits from the command line: CSV in, one result row per input row out."""

import csv

import pytest

from snakemj.cli import main
from snakemj.params import ParameterError
from snakemj.tables import read_gait_table


def _write(tmp_path, text):
    path = tmp_path / "gaits.csv"
    path.write_text(text)
    return path


def test_bad_rows_are_reported_by_line_and_do_not_stop_the_others(tmp_path, capsys):
    src = _write(tmp_path, "alpha,beta,omega\n30,60,2\nabc,60,2\n95,60,2\n20,40,4\n,,\n")
    out = tmp_path / "results.csv"
    assert main(["evaluate", "--gaits", str(src), "--out", str(out), "--backend", "kinematic"]) == 0
    err = capsys.readouterr().err
    assert f"{src}:3: skipped: alpha, beta and omega must be numbers" in err
    assert f"{src}:4: skipped: alpha = 95 deg is outside the allowed range 3-90 deg" in err
    rows = list(csv.DictReader(out.open()))
    assert [r["line"] for r in rows] == ["2", "3", "4", "5", "6"]
    assert [r["status"].split(":")[0] for r in rows] == ["ok", "invalid", "invalid", "ok", "invalid"]
    assert float(rows[0]["power"]) == pytest.approx(18.323, rel=1e-4)
    assert float(rows[3]["speed"]) > 1.0


def test_missing_column_is_one_error(tmp_path):
    src = _write(tmp_path, "alpha,omega\n30,2\n")
    with pytest.raises(ParameterError, match="missing beta"):
        read_gait_table(src)


def test_results_go_to_stdout_without_out(tmp_path, capsys):
    src = _write(tmp_path, "omega,alpha,beta,comment\n2,30,60,first\n")
    assert main(["evaluate", "--gaits", str(src), "--backend", "kinematic"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("line,alpha_deg,beta_deg,omega,power,speed")
    assert len(lines) == 2


def test_gaits_and_single_gait_options_exclude_each_other(tmp_path, capsys):
    src = _write(tmp_path, "alpha,beta,omega\n30,60,2\n")
    assert main(["evaluate", "--gaits", str(src), "--alpha", "30"]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(["evaluate", "--alpha", "30", "--beta", "60"]) == 2
    assert "missing --omega" in capsys.readouterr().err
