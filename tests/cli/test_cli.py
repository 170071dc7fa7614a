"""The command line: output formats and one-line errors with a non-zero exit."""

import csv
import errno
import importlib.metadata
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

import snakemj
from snakemj.cli import build_parser, main
from snakemj.cli import evaluate as cli_evaluate
from snakemj.cli.options import robot_from
from snakemj.cli.reproduce import config_from
from snakemj.output import tables
from snakemj.params import Controller, Robot
from snakemj.physics import native


def test_evaluate_json_has_power_and_speed(capsys):
    assert main(["evaluate", "--alpha", "30", "--beta", "60", "--omega", "2",
                 "--backend", "kinematic", "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["power_W"] == pytest.approx(18.32, rel=1e-3) and rec["speed_m_s"] > 2.7
    assert rec["status"] == "ok" and rec["kernel"] == native.kernel_form()
    assert (rec["alpha_deg"], rec["beta_deg"], rec["omega_rad_s"]) == (30, 60, 2)  # as given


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
        (["--alpha", "30", "--beta", "60", "--omega", "2", "--step-control"],
         "step_control needs backend 'mujoco' and ground 'coulomb'"),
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
    proc = subprocess.run([sys.executable, "-m", "snakemj", "evaluate", *args],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "error:" in proc.stderr


def test_json_is_strict_with_null_for_nan(capsys):
    """The contact ground measures no dissipation (NaN): JSON says null, never NaN."""
    assert main(["evaluate", "--alpha", "30", "--beta", "60", "--omega", "2", "--json"]) == 0
    text = capsys.readouterr().out
    rec = json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in JSON output"))
    assert rec["dissipated_W"] is None and rec["ground"] == "contact"


def test_version_and_module_entry_point():
    proc = subprocess.run([sys.executable, "-m", "snakemj", "--version"],
                          capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == f"snakemj {snakemj.__version__}"
    assert snakemj.__version__ == importlib.metadata.version("snakemj")


@pytest.mark.parametrize("command", ["evaluate", "validate", "render", "view", "reproduce"])
def test_every_command_shows_defaults_in_help(command, capsys):
    with pytest.raises(SystemExit) as info:
        build_parser().parse_args([command, "--help"])
    assert info.value.code == 0
    out = capsys.readouterr().out
    assert "(default: " in out and "None)" not in out


@pytest.mark.parametrize("command", ["evaluate", "render", "view"])
def test_commands_that_simulate_share_the_robot_options(command):
    extra = ["--out", "x.gif"] if command == "render" else []
    args = build_parser().parse_args([command, "--alpha", "30", "--beta", "60", "--omega", "2",
                                      "--links", "4", "--ct", "0.2", "--cn", "5", "--mass", "2",
                                      "--half-length", "0.5", "--friction", "rolling", *extra])
    assert robot_from(args) == Robot(n_links=4, c_t=0.2, c_n=5.0, mass=2.0, half_length=0.5,
                                     friction="rolling")


def test_reproduce_defaults_are_the_default_config():
    """Default options give exactly the default configuration, hence the same cache keys."""
    from snakemj.pipeline.reproduce import ReproduceConfig

    assert config_from(build_parser().parse_args(["reproduce"])) == ReproduceConfig()
    quick = config_from(build_parser().parse_args(["reproduce", "--quick"]))
    assert quick == ReproduceConfig.quick_config()
    custom = config_from(build_parser().parse_args(
        ["reproduce", "--quick", "--links", "8", "--cn", "20", "--kp", "2e5", "--kd", "300"]))
    assert custom.robot == Robot(n_links=8, c_n=20.0)
    assert custom.controller == Controller(kp=2e5, kd=300.0)


def test_reproduce_on_the_dry_ground_and_a_coarse_grid():
    """--ground coulomb runs the model's reference without the perfect-tracking stages."""
    from snakemj.pipeline.reference_study import ReferenceSettings

    coulomb = config_from(build_parser().parse_args(
        ["reproduce", "--ground", "coulomb", "--mu-t", "0.1", "--mu-n", "1", "--grid", "29",
         "58", "1.5", "--as-size", "16", "30"]))
    assert coulomb.ground == "coulomb" and coulomb.compare_backend is None
    assert coulomb.reference == ReferenceSettings.coulomb()
    assert not coulomb.reference.studies and not coulomb.reference.kinematic_reference
    assert (coulomb.robot.mu_t, coulomb.robot.mu_n) == (0.1, 1.0)
    assert coulomb.grid.shape == (4, 4, 4) and coulomb.grid.size == 64
    assert (coulomb.as_pop, coulomb.as_gen) == (16, 30)
    with pytest.raises(SystemExit):  # argparse: three numbers or nothing
        build_parser().parse_args(["reproduce", "--grid", "3", "6"])
    assert main(["reproduce", "--grid", "0", "6", "0.5", "--out", "/nonexistent/x"]) == 2


def test_bad_gain_is_one_line_and_exit_2(capsys):
    assert main(["evaluate", "--alpha", "30", "--beta", "60", "--omega", "2", "--kp", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "snakemj: error: kp must be > 0, got 0"


def test_missing_output_folder_fails_before_any_gait(tmp_path, monkeypatch, capsys):
    src = tmp_path / "g.csv"
    src.write_text("alpha,beta,omega\n30,60,2\n")
    monkeypatch.setattr(cli_evaluate, "evaluate",
                        lambda *a, **k: pytest.fail("evaluated before checking --out"))
    out = tmp_path / "no" / "such" / "r.csv"
    assert main(["evaluate", "--gaits", str(src), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"snakemj: error: cannot write {out}: the folder {out.parent} does not exist"


def test_failed_write_keeps_the_results_in_a_fallback_file(tmp_path, monkeypatch, capsys):
    """A full disk at the last step: one line names the fallback file, which holds every row."""
    src = tmp_path / "g.csv"
    src.write_text("alpha,beta,omega\n30,60,2\n20,40,4\n")
    out = tmp_path / "r.csv"
    real = tables.atomic_write_text

    def full_disk(path, text):
        if Path(path) == out:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        real(path, text)

    monkeypatch.setattr(tables, "atomic_write_text", full_disk)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    assert main(["evaluate", "--gaits", str(src), "--out", str(out), "--backend", "kinematic"]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("snakemj:")]
    assert len(err) == 1 and "No space left on device" in err[0]
    kept = Path(err[0].split("kept in ")[1].split(";")[0])
    rows = list(csv.DictReader(kept.open()))
    assert [r["status"] for r in rows] == ["ok", "ok"] and not out.exists()


def test_view_without_display_points_to_render(monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert main(["view", "--alpha", "30", "--beta", "60", "--omega", "2"]) == 3
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "needs a display" in err and "snakemj render" in err


def test_scheduler_without_dask_names_the_extra(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    assert main(["evaluate", "--alpha", "30", "--beta", "60", "--omega", "2",
                 "--scheduler", "tcp://127.0.0.1:8786"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == 'snakemj: error: --scheduler needs distributed: pip install "snakemj[dask]"'


def test_reproduce_full_disk_says_the_stages_are_cached(tmp_path, monkeypatch, capsys):
    import snakemj.output.report
    import snakemj.pipeline.reproduce

    monkeypatch.setattr(snakemj.pipeline.reproduce, "reproduce", lambda *a, **k: object())

    def full_disk(result, out):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(out / "fronts" / "x.csv"))

    monkeypatch.setattr(snakemj.output.report, "write_report", full_disk)
    assert main(["reproduce", "--quick", "--out", str(tmp_path), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "No space left on device" in err
    assert f"kept in {tmp_path / 'cache'}" in err and "run the same command again" in err


def test_reproduce_refuses_an_output_folder_that_is_a_file(tmp_path, capsys):
    (tmp_path / "f").write_text("")
    assert main(["reproduce", "--quick", "--out", str(tmp_path / "f" / "out")]) == 2
    assert "is not a folder" in capsys.readouterr().err


def test_render_checks_every_output_path_before_simulating(tmp_path, capsys):
    out = tmp_path / "no" / "x.gif"
    assert main(["render", "--alpha", "30", "--beta", "60", "--omega", "2", "--out", str(out)]) == 2
    assert capsys.readouterr().err.strip().endswith(f"the folder {out.parent} does not exist")
    assert main(["render", "--alpha", "30", "--beta", "60", "--omega", "2",
                 "--out", str(tmp_path / "x.gif"), "--strip", str(tmp_path / "no" / "s.png")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_step_control_on_the_dry_ground_meets_the_power_target(capsys):
    """The coulomb ground's step control is on by default: a gait 2.2e-3 off at its planned step
    (--no-step-control) ends within the 5e-4 target, as with --step-control."""
    import mujoco

    from snakemj.model.coulomb import MIN_MUJOCO

    args = ["evaluate", "--alpha", "21", "--beta", "168", "--omega", "5", "--ground", "coulomb",
            "--json", "--threads", "1"]
    version = tuple(int(p) for p in mujoco.__version__.split(".")[:3])
    if version < MIN_MUJOCO:  # the lowest supported MuJoCo has no contact sensors
        assert main(args) == 2
        assert "the coulomb ground needs MuJoCo >= 3.3.5" in capsys.readouterr().err
        return
    records = []
    for flag in (["--no-step-control"], [], ["--step-control"]):
        assert main(args + flag) == 0
        records.append(json.loads(capsys.readouterr().out))
    plain, default, controlled = records
    assert abs(plain["power_W"] / plain["dissipated_W"] - 1) > 1e-3
    assert abs(controlled["power_W"] / controlled["dissipated_W"] - 1) <= 5e-4
    assert default["power_W"] == controlled["power_W"]
