"""Many gaits from the command line: CSV in, one result row per input row out."""

import csv

import numpy as np
import pytest

from snakemj.cli import main
from snakemj.engine.evaluation import RESULT_COLUMNS
from snakemj.output.tables import format_rows, read_gait_table, write_grid_csv
from snakemj.params import ParameterError
from snakemj.study.grid import GridSpec, compute_grid


def _write(tmp_path, text):
    path = tmp_path / "gaits.csv"
    path.write_text(text)
    return path


def test_bad_rows_are_reported_by_line_and_do_not_stop_the_others(tmp_path, capsys):
    src = _write(tmp_path, "alpha,beta,omega\n30,60,2\nabc,60,2\n95,60,2\n20,40,4\n,,\n")
    out = tmp_path / "results.csv"
    # Refused rows make the exit status 2 (bad input), after the other rows are written.
    assert main(["evaluate", "--gaits", str(src), "--out", str(out), "--backend", "kinematic"]) == 2
    err = capsys.readouterr().err
    assert f"{src}:3: skipped: alpha, beta and omega must be numbers" in err
    assert f"{src}:4: skipped: alpha = 95 deg is outside the allowed range 3-90 deg" in err
    rows = list(csv.DictReader(out.open()))
    assert [r["line"] for r in rows] == ["2", "3", "4", "5", "6"]
    assert [r["status"].split(":")[0] for r in rows] == ["ok", "invalid", "invalid", "ok", "invalid"]
    assert float(rows[0]["power_W"]) == pytest.approx(18.323, rel=1e-4)
    assert float(rows[3]["speed_m_s"]) > 1.0
    assert rows[1]["alpha_deg"] == "abc" and rows[1]["power_W"] == ""  # echoed; missing is empty


def test_missing_column_is_one_error(tmp_path):
    src = _write(tmp_path, "alpha,omega\n30,2\n")
    with pytest.raises(ParameterError, match="missing beta"):
        read_gait_table(src)


def test_results_go_to_stdout_without_out(tmp_path, capsys):
    src = _write(tmp_path, "omega,alpha,beta,comment\n2,30,60,first\n")
    assert main(["evaluate", "--gaits", str(src), "--backend", "kinematic"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("line,alpha_deg,beta_deg,omega_rad_s,power_W,speed_m_s,")
    assert len(lines) == 2


def test_gaits_and_single_gait_options_exclude_each_other(tmp_path, capsys):
    src = _write(tmp_path, "alpha,beta,omega\n30,60,2\n")
    assert main(["evaluate", "--gaits", str(src), "--alpha", "30"]) == 2
    assert "not both" in capsys.readouterr().err
    assert main(["evaluate", "--alpha", "30", "--beta", "60"]) == 2
    assert "missing --omega" in capsys.readouterr().err


def test_inputs_are_echoed_exactly_as_written(tmp_path, capsys):
    """30 deg goes in, 30 comes out: not 29.999999999999996 from a round trip through radians."""
    src = _write(tmp_path, "alpha_deg,beta_deg,omega_rad_s\n30,60,2\n0.1e2,6.00,0.5\n")
    assert main(["evaluate", "--gaits", str(src), "--backend", "kinematic"]) == 0
    rows = list(csv.DictReader(capsys.readouterr().out.splitlines()))
    assert [(r["alpha_deg"], r["beta_deg"], r["omega_rad_s"]) for r in rows] == [
        ("30", "60", "2"), ("0.1e2", "6.00", "0.5")]


def test_spreadsheet_csv_with_bom_and_crlf_is_read(tmp_path):
    path = tmp_path / "excel.csv"
    path.write_bytes("\ufeffAlpha,Beta,Omega\r\n30,60,2\r\n45,120,2.5\r\n".encode("utf-8"))
    table = read_gait_table(path)
    assert table.errors == {} and table.lines.tolist() == [2, 3]
    np.testing.assert_allclose(table.gaits[1], [np.radians(45), np.radians(120), 2.5])


def test_result_file_feeds_back_with_the_same_numbers(tmp_path, capsys):
    """Any result file is a gait table: evaluating it again gives the same rows, bit for bit."""
    src = _write(tmp_path, "alpha,beta,omega\n30,60,2\n20,40,4\n")
    first, second = tmp_path / "first.csv", tmp_path / "second.csv"
    assert main(["evaluate", "--gaits", str(src), "--out", str(first), "--backend", "kinematic"]) == 0
    assert main(["evaluate", "--gaits", str(first), "--out", str(second),
                 "--backend", "kinematic"]) == 0
    assert first.read_text() == second.read_text()


def test_grid_csv_has_the_grid_nodes_in_degrees(tmp_path):
    spec = GridSpec(alpha_step_deg=29.0, beta_step_deg=58.0, omega_step=1.5)
    data = compute_grid(spec, cache_dir=tmp_path, backend="kinematic")
    out = write_grid_csv(data, tmp_path / "grid.csv")
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == spec.size and tuple(rows[0]) == RESULT_COLUMNS
    assert {float(r["alpha_deg"]) for r in rows} == set(spec.axes_deg[0])
    np.testing.assert_array_equal([float(r["power_W"]) for r in rows], data.power.ravel())
    back = read_gait_table(out)  # and it is a gait table
    assert back.errors == {} and len(back.gaits) == spec.size


def test_missing_values_are_empty_everywhere():
    text = format_rows([{"alpha_deg": 30.0, "power_W": float("nan"), "speed_m_s": None}],
                       ("alpha_deg", "power_W", "speed_m_s"))
    assert text.splitlines()[1] == "30.0,,"
