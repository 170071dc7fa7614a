"""``snakemj evaluate --family``: one gait by --param, a table by the family's columns."""

import csv
import io
import json

import numpy as np
import pytest

from snakemj import evaluate
from snakemj.cli import main
from snakemj.physics.families import family


def test_one_gait_of_a_family_is_the_serpenoid_with_its_params_set(capsys):
    assert main(["evaluate", "--family", "harmonic", "--alpha", "45", "--beta", "90",
                 "--omega", "2", "--param", "s3_deg=10", "--param", "c3_deg=30",
                 "--backend", "kinematic", "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["family"] == "harmonic"
    assert (rec["s3_deg"], rec["c3_deg"]) == pytest.approx((10, 30), rel=1e-14)
    want = evaluate([[np.radians(45), np.radians(90), 2.0, np.radians(10), np.radians(30)]],
                    backend="kinematic", family="harmonic")
    assert rec["power_W"] == want.power[0] and rec["speed_m_s"] == want.speed[0]


def test_zero_added_harmonic_is_the_serpenoid(capsys):
    assert main(["evaluate", "--family", "harmonic", "--alpha", "45", "--beta", "90",
                 "--omega", "2", "--backend", "kinematic", "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    plain = evaluate([[np.radians(45), np.radians(90), 2.0]], backend="kinematic")
    assert rec["power_W"] == pytest.approx(plain.power[0], rel=1e-12)


def test_a_family_table_gives_one_row_per_input_row(tmp_path, capsys):
    path = tmp_path / "gaits.csv"
    path.write_text("alpha_deg,beta_deg,omega_rad_s,taper\n45,90,2,0.5\n45,90,2,3\n")
    assert main(["evaluate", "--family", "taper", "--gaits", str(path),
                 "--backend", "kinematic"]) == 2  # one row refused
    captured = capsys.readouterr()
    rows = list(csv.DictReader(io.StringIO(captured.out)))
    assert list(rows[0])[:6] == ["line", "alpha_deg", "beta_deg", "omega_rad_s", "taper",
                                 "power_W"]
    assert rows[0]["status"] == "ok" and float(rows[0]["power_W"]) > 0
    assert rows[1]["status"].startswith("invalid: taper = 3 is outside [-1, 1]")


def test_family_options_are_checked(capsys):
    base = ["evaluate", "--alpha", "45", "--beta", "90", "--omega", "2", "--backend", "kinematic"]
    assert main(base + ["--param", "s3_deg=10"]) == 2
    assert "--family" in capsys.readouterr().err
    assert main(base + ["--family", "harmonic", "--param", "a4_deg=10"]) == 2
    assert "s3_deg, c3_deg" in capsys.readouterr().err
    assert main(base + ["--family", "harmonic", "--param", "s3_deg=80"]) == 2
    assert "outside [-45, 45]" in capsys.readouterr().err


def test_every_family_has_columns_with_units():
    for name in ("taper", "harmonic2", "fourier2"):
        fam = family(name, n_links=4)
        assert len(fam.columns) == fam.n_var == len(set(fam.columns))
        assert all(c.endswith(("_deg", "_rad_s")) or c == "taper" for c in fam.columns)
