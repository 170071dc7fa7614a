"""Tests of snakemj.output.gl and snakemj.output.render: back-end choice, frames, videos, the command line.

Rendering tests use 160 x 90 frames and about a second of video. They are
skipped, with the back-end's install hint as the reason, where no OpenGL
back-end works (the choice logic itself is tested with fake probes).
"""

from __future__ import annotations

import os
import pathlib

import imageio.v2 as imageio_v2
import imageio.v3 as iio
import numpy as np

import pytest

from snakemj.output import gl, media, render, stills
from snakemj.cli import main
from snakemj.engine.evaluate import evaluate
from snakemj.params import Gait, ParameterError, Robot

GAIT = Gait.from_degrees(25.0, 60.0, 2.0)  # the sliding optimum shown in renders/sample.gif
SMALL = (160, 90)  # px


@pytest.fixture(scope="module")
def scores():
    return evaluate(GAIT, Robot(), ground="contact")


@pytest.fixture(scope="module")
def backend() -> str:
    try:
        with render.FrameRenderer(size=(16, 16)) as renderer:
            return renderer.backend
    except gl.RenderBackendError as exc:
        if os.environ.get("CI"):  # CI installs an EGL stack (.ci/run): never skip there
            pytest.fail(f"no OpenGL back-end on CI: {exc}")
        pytest.skip(f"no OpenGL back-end: {exc}")


# --- back-end choice -------------------------------------------------------------------


def _no_probe(backend: str) -> str | None:
    raise AssertionError(f"probed {backend} although MUJOCO_GL was set")


@pytest.mark.parametrize("value, expected", [("egl", "egl"), (" OSMesa ", "osmesa"),
                                             ("glfw", "glfw")])
def test_mujoco_gl_is_respected_without_probing(value: str, expected: str) -> None:
    assert gl.choose_backend(environ={"MUJOCO_GL": value}, probe=_no_probe) == expected


def test_unknown_mujoco_gl_is_one_line_error() -> None:
    with pytest.raises(gl.RenderBackendError, match="MUJOCO_GL='vulkan'") as info:
        gl.choose_backend(environ={"MUJOCO_GL": "vulkan"}, probe=_no_probe)
    assert "\n" not in str(info.value)


def test_first_working_backend_in_order(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(gl, "_loaded_platform", lambda: None)
    tried = []

    def probe(backend: str) -> str | None:
        tried.append(backend)
        return None if backend == "osmesa" else "libEGL.so.1: cannot open shared object file"

    assert gl.choose_backend(environ={}, probe=probe) == "osmesa"
    assert tried == ["egl", "osmesa"]
    tried.clear()
    assert gl.choose_backend(environ={}, probe=lambda b: tried.append(b)) == "egl"
    assert tried == ["egl"]


def test_no_backend_says_what_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(gl, "_loaded_platform", lambda: None)
    with pytest.raises(gl.RenderBackendError) as info:
        gl.choose_backend(environ={}, probe=lambda b: f"{b} library not found")
    message = str(info.value)
    assert "\n" not in message
    assert "egl: egl library not found" in message and "osmesa: osmesa" in message
    assert "apt-get install libegl1 libgl1 libgl1-mesa-dri" in message
    assert "apt-get install libosmesa6" in message


def test_failing_context_is_one_line_error(monkeypatch: pytest.MonkeyPatch) -> None:
    # What a missing libOSMesa looks like from inside PyOpenGL.
    def broken(name: str):
        raise AttributeError("'NoneType' object has no attribute 'glGetError'")

    monkeypatch.setattr(gl, "_loaded_platform", lambda: None)
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    monkeypatch.setattr(gl.importlib, "import_module", broken)
    with pytest.raises(gl.RenderBackendError) as info:
        gl.create_context("osmesa", 16, 16)
    assert "\n" not in str(info.value) and "apt-get install libosmesa6" in str(info.value)


# --- simulation for rendering ----------------------------------------------------------


def test_sampled_com_moves_at_the_evaluated_speed(scores) -> None:
    # One whole period, sampled at 8 frames: |CoM displacement| / T is evaluate()'s speed.
    traj = render.simulate_frames(GAIT, interval=GAIT.period / 8, count=9)
    assert traj.dt <= render.MAX_DT and np.isclose(GAIT.period / 8 / traj.dt,
                                                   round(GAIT.period / 8 / traj.dt))
    np.testing.assert_allclose(traj.time, np.arange(9) * GAIT.period / 8)
    speed = np.hypot(*(traj.com[8] - traj.com[0])) / GAIT.period
    np.testing.assert_allclose(speed, scores.speed[0], rtol=1e-2)
    assert np.all(np.isfinite(traj.power))


# --- frames and files ------------------------------------------------------------------


def test_frames_are_not_blank_and_change(backend: str) -> None:
    traj = render.simulate_frames(GAIT, interval=0.25, count=3)
    with render.FrameRenderer(size=SMALL, backend=backend) as renderer:
        frames = [renderer.render(s, trail=traj.com[: k + 1]) for k, s in enumerate(traj.state)]
    for frame in frames:
        assert frame.shape == (SMALL[1], SMALL[0], 3) and frame.dtype == np.uint8
        assert frame.std() > 10.0  # floor grid and snake, not a flat colour
    diff = [np.abs(a.astype(int) - b).mean() for a, b in zip(frames[:-1], frames[1:])]
    assert min(diff) > 0.5
    captioned = media.annotate(frames[0], top_left=["alpha 25.0 deg"])
    assert np.abs(captioned.astype(int) - frames[0]).sum() > 0


@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_video_reads_back_with_frame_count_and_size(backend: str, scores, suffix: str,
                                                    tmp_path: pathlib.Path) -> None:
    out = tmp_path / f"gait{suffix}"
    calls = []
    info = render.render_gait(GAIT, seconds=1.0, fps=10, size=SMALL, out=out,
                              evaluation=scores, backend=backend, progress=calls.append)
    assert info.path == out and info.frames == 10 and sum(calls) == 10
    assert info.gl_backend == backend and info.speed == scores.speed[0]
    if suffix == ".mp4":
        with imageio_v2.get_reader(out, format="FFMPEG") as reader:
            frames = np.stack([frame for frame in reader.iter_data()])
    else:
        frames = iio.imread(out, index=None, mode="RGB")
    assert frames.shape == (10, SMALL[1], SMALL[0], 3)
    assert frames[-1].std() > 10.0


def test_contact_sheet_and_strip(backend: str, scores, tmp_path: pathlib.Path) -> None:
    sheet = stills.contact_sheet(GAIT, n_frames=4, columns=2, size=(96, 54),
                                 out=tmp_path / "sheet.png", evaluation=scores, backend=backend)
    assert iio.imread(sheet.path).shape[:2] == (2 * 54 + 4, 2 * 96 + 4) == sheet.size[::-1]
    strip = stills.body_strip(GAIT, n_shapes=4, size=(400, 300), out=tmp_path / "strip.png",
                              evaluation=scores)
    assert iio.imread(strip.path).shape[:2] == (300, 400) and strip.gl_backend == "none"


def test_link_segments_form_a_chain_of_link_length() -> None:
    robot = Robot(n_links=4)
    traj = render.simulate_frames(GAIT, robot, interval=0.3, count=3)
    seg = stills.link_segments(traj, robot)
    assert seg.shape == (3, 4, 2, 2)
    np.testing.assert_allclose(np.linalg.norm(seg[:, :, 1] - seg[:, :, 0], axis=-1), 2.0)
    np.testing.assert_allclose(seg[:, 1:, 0], seg[:, :-1, 1], atol=1e-6)  # joints connect


# --- options and the command line ------------------------------------------------------


@pytest.mark.parametrize("kwargs, match", [
    ({"out": "a.avi"}, r"\.mp4 or \.gif"),
    ({"out": "a.mp4", "size": (161, 90)}, "even"),
    ({"out": "a.gif", "size": (8, 90)}, "16-4096"),
    ({"out": "a.gif", "fps": 0}, "fps"),
])
def test_bad_video_options(kwargs: dict, match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        render.check_video(**kwargs)


def _cli(*extra: str) -> list[str]:
    return ["render", "--alpha", "25", "--beta", "60", "--omega", "2", *extra]


def test_cli_bad_extension_is_one_line_and_exit_2(tmp_path, capsys) -> None:
    assert main(_cli("--out", str(tmp_path / "gait.avi"))) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("snakemj: error:") and ".mp4 or .gif" in err and "\n" not in err
    assert not (tmp_path / "gait.avi").exists()


def test_cli_gait_outside_search_space_exit_2(tmp_path, capsys) -> None:
    argv = ["render", "--alpha", "25", "--beta", "60", "--omega", "9", "--out",
            str(tmp_path / "g.gif")]
    assert main(argv) == 2
    assert "omega" in capsys.readouterr().err


def test_cli_without_backend_exit_3(tmp_path, capsys, monkeypatch) -> None:
    def none_works(**_: object) -> str:
        raise gl.RenderBackendError("no off-screen OpenGL back-end works; install libosmesa6")

    monkeypatch.setattr(render.gl, "choose_backend", none_works)
    assert main(_cli("--seconds", "0.2", "--out", str(tmp_path / "g.gif"))) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == "snakemj: error: no off-screen OpenGL back-end works; install libosmesa6"


def test_cli_writes_video_and_strip(backend, tmp_path, capsys) -> None:
    out, strip = tmp_path / "g.gif", tmp_path / "strip.png"
    assert main(_cli("--seconds", "0.5", "--fps", "10", "--size", "160x90", "--out", str(out),
                     "--strip", str(strip))) == 0
    assert out.exists() and strip.exists()
    assert "5 frames 160x90" in capsys.readouterr().out


def test_diverged_gait_is_refused_before_any_file(tmp_path: pathlib.Path) -> None:
    """Gains 1e4 times too stiff for a 0.2 kg, 0.1 m link at the default step diverge: the
    video is refused with the gains and the fix named, and no file is written (no OpenGL
    context is needed to find out)."""
    from snakemj.params import Controller

    robot = Robot(n_links=8, mass=0.2, half_length=0.05, c_t=0.05, c_n=2.0)
    out = tmp_path / "diverged.gif"
    with pytest.raises(render.GaitDivergedError, match="kp 100000"):
        render.render_gait(Gait.from_degrees(30, 60, 2.0), robot,
                           controller=Controller(kp=1e5, kd=200.0), seconds=0.5, fps=10,
                           size=(160, 90), out=out)
    assert not out.exists() and not list(tmp_path.iterdir())
