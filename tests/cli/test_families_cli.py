"""``snakemj families``: the quick study end to end, its outputs and its errors."""

import json

from snakemj.cli import main


def test_quick_families_study_writes_its_outputs(tmp_path, capsys):
    out = tmp_path / "families"
    assert main(["families", "--quick", "--no-video", "--no-progress", "--out", str(out)]) == 0
    report = (out / "report.md").read_text()
    assert "| viscous | sliding | harmonic | 5 |" in report
    assert "## On MuJoCo" in report and "| contact | sliding | taper | 0.5 |" in report
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["savings"]) == {"viscous/sliding/taper", "viscous/sliding/harmonic"}
    for name in ("fronts.png", "savings.png", "fronts/viscous_sliding_taper.csv"):
        assert (out / name).stat().st_size > 0
    header = (out / "fronts/viscous_sliding_harmonic.csv").read_text().splitlines()[0]
    assert header == "alpha_deg,beta_deg,omega_rad_s,s3_deg,c3_deg,power_W,speed_m_s"
    # A second run reads every stage from the cache and writes the same tables.
    assert main(["families", "--quick", "--no-video", "--no-progress", "--out", str(out)]) == 0
    again = (out / "report.md").read_text()
    assert again.split("Computed in")[0] == report.split("Computed in")[0]


def test_the_families_must_start_with_the_serpenoid(tmp_path, capsys):
    assert main(["families", "--quick", "--families", "taper", "serpenoid",
                 "--out", str(tmp_path)]) == 2
    assert "starts with the serpenoid" in capsys.readouterr().err
