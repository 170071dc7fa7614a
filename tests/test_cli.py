"""The command line: output formats and one-line errors with a non-zero exit."""

import json
import subprocess
import sys

import pytest

from snakemj.cli import main


def test_evaluate_json_has_power_and_speed(capsys):
    assert main(["evaluate", "--alpha", "30", "--beta", "60", "--omega", "2",
                 "--backend", "kinematic", "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["power"] == pytest.approx(18.32, rel=1e-3) and rec["speed"] > 2.7
    assert rec["status"] == "ok"


def test_evaluate_human_readable(capsys):
    assert main(["evaluate", "--alpha", "30", "--beta", "60", "--omega", "2",
                 "--backend", "kinematic"]) == 0
    out = capsys.readouterr().out
    assert "power" in out and " W" in out and "m/s" in out
    assert "heading drift" in out  # the whole-cycle window measures it


def test_evaluate_human_readable_mujoco_half_window(capsys):
    """The MuJoCo default measures half a cycle: no lateral line, the mirror test instead."""
    assert main(["evaluate", "--alpha", "30", "--beta", "60", "--omega", "2",
                 "--ground", "viscous"]) == 0
    out = capsys.readouterr().out
    assert "mirror" in out and "lateral     " not in out
    assert "status      ok after 0.5 measured cycles" in out


@pytest.mark.parametrize(
    "args, message",
    [
        (["--alpha", "95", "--beta", "60", "--omega", "2"], "alpha = 95 deg is outside"),
        (["--alpha", "30", "--beta", "0", "--omega", "2"], "beta = 0 deg is outside"),
        (["--alpha", "30", "--beta", "60", "--omega", "9"], "omega = 9 rad/s is outside"),
        (["--alpha", "30", "--beta", "60", "--omega", "2", "--links", "1"], "n_links must be >= 2"),
        (["--alpha", "30", "--beta", "60", "--omega", "2", "--mass", "0"], "mass must be > 0"),
        (["--alpha", "30", "--beta", "60", "--omega", "2", "--ct", "0"], "c_t must be > 0"),
        (["--alpha", "30", "--beta", "60", "--omega", "2", "--half-length", "-1"],
         "half_length must be > 0"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args, message, capsys):
    assert main(["evaluate", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1 and "Traceback" not in err


@pytest.mark.parametrize(
    "args",
    [
        ["--alpha", "nan", "--beta", "60", "--omega", "2"],
        ["--alpha", "abc", "--beta", "60", "--omega", "2"],
        ["--alpha", "30", "--beta", "60", "--omega", "2", "--friction", "icy"],
        ["--alpha", "30", "--beta", "60", "--omega", "2", "--backend", "gpu"],
        ["--alpha", "30", "--beta", "60", "--omega", "2", "--ground", "ice"],
    ],
)
def test_parse_errors_exit_non_zero_without_traceback(args):
    proc = subprocess.run([sys.executable, "-m", "snakemj.cli", "evaluate", *args],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "error:" in proc.stderr
