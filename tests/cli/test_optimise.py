"""``snakemj optimise``, and ``render`` refusing a diverged gait.

The cheap tests run the perfect-tracking backend; one on MuJoCo with a video is slow.
"""

import json
import os

import pytest

from snakemj.cli import main
from snakemj.output import gl

SMALL = ["--links", "8", "--half-length", "0.05", "--mass", "0.2", "--ct", "0.05", "--cn", "2"]


def test_optimise_prints_and_writes_its_table(tmp_path, capsys) -> None:
    out = tmp_path / "best.csv"
    status = main(["optimise", *SMALL, "--backend", "kinematic", "--speed", "0.05", "0.1",
                   "--top-speed", "--out", str(out), "--threads", "1"])
    assert status == 0
    text = capsys.readouterr().out
    assert "target m/s" in text and "CoT" in text and "top" in text
    lines = out.read_text().splitlines()
    assert lines[0].startswith("target_m_s,alpha_deg,beta_deg,omega_rad_s,power_W,speed_m_s")
    assert len(lines) == 4 and lines[1].startswith("0.05,")


def test_optimise_a_gait_family(tmp_path, capsys) -> None:
    out = tmp_path / "best.csv"
    assert main(["optimise", "--links", "4", "--backend", "kinematic", "--ground", "viscous",
                 "--family", "harmonic", "--speed", "0.5", "--out", str(out),
                 "--threads", "1"]) == 0
    text = capsys.readouterr().out
    assert "family harmonic" in text and "s3_deg" in text
    lines = out.read_text().splitlines()
    assert lines[0].startswith("target_m_s,family,alpha_deg,beta_deg,omega_rad_s,s3_deg,"
                               "c3_deg,power_W")
    assert lines[1].startswith("0.5,harmonic,")
    assert main(["optimise", "--family", "taper", "--speed", "0.5", "--video",
                 str(tmp_path / "x.gif")]) == 2
    assert "serpenoid gaits only" in capsys.readouterr().err


def test_optimise_writes_json(tmp_path) -> None:
    out = tmp_path / "best.json"
    assert main(["optimise", *SMALL, "--backend", "kinematic", "--speed", "0.1",
                 "--out", str(out), "--threads", "1"]) == 0
    rows = json.loads(out.read_text())
    assert rows[0]["status"] == "ok" and abs(rows[0]["speed_m_s"] / 0.1 - 1) <= 0.01


@pytest.mark.parametrize("argv, message", [
    ([], "ask for --speed"),
    (["--speed", "99"], "above this robot's top speed"),
    (["--speed", "0.1", "--out", "x.txt"], ".csv or .json"),
])
def test_optimise_bad_input_is_one_line(argv, message, capsys) -> None:
    assert main(["optimise", *SMALL, "--backend", "kinematic", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


def test_render_refuses_a_diverged_gait_and_writes_nothing(tmp_path, capsys) -> None:
    out = tmp_path / "gait.mp4"
    status = main(["render", "--alpha", "30", "--beta", "60", "--omega", "2", *SMALL,
                   "--kp", "1e5", "--kd", "200", "--out", str(out)])
    assert status == 1
    assert not out.exists()
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("snakemj: error")]
    assert len(err) == 1
    assert "too stiff" in err[0] and "--kp 50 --kd 0.1" in err[0]


@pytest.mark.slow
def test_optimise_on_mujoco_renders_its_result(tmp_path) -> None:
    try:
        gl.choose_backend()
    except gl.RenderBackendError as exc:
        if os.environ.get("CI"):
            pytest.fail(f"no OpenGL back-end on CI: {exc}")
        pytest.skip(f"no OpenGL back-end: {exc}")
    video = tmp_path / "best.gif"
    assert main(["optimise", *SMALL, "--speed", "0.13", "--video", str(video),
                 "--threads", "1"]) == 0
    assert video.stat().st_size > 0
    assert main(["render", "--alpha", "19.6", "--beta", "49.9", "--omega", "1.79", *SMALL,
                 "--out", str(tmp_path / "again.gif"), "--seconds", "1",
                 "--size", "160x90"]) == 0
