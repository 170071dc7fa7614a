"""examples/learn_gait_cma.py runs, shortened, and places its gait beside the serpenoid front."""

import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("cma")

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "learn_gait_cma.py"


def test_learn_gait_cma_shortened(tmp_path):
    proc = subprocess.run([sys.executable, str(EXAMPLE), "--weights", "0.1", "--iterations", "2",
                           "--popsize", "4", "--out", "out", "--no-video"], cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "against the serpenoid front" in proc.stdout
    rows = (tmp_path / "out" / "learned_gaits.csv").read_text().splitlines()
    assert len(rows) == 2 and rows[0].startswith("weight,a1_deg")
    speed, power, excess = (float(v) for v in rows[1].split(",")[-3:])
    # Two short generations from the serpenoid optimum: a moving gait near the front.
    assert speed > 0.5 and power > 0 and excess > -0.05
    assert (tmp_path / "out" / "learned_front.png").stat().st_size > 0
