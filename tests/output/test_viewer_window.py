"""snakemj view in a real window: a virtual display (Xvfb), screenshots, the snake's pixels.

The viewer runs in a subprocess on its own X display, so that its OpenGL (GLX through GLFW)
never meets the EGL of the rendering tests in this process. Where Xvfb, Pillow's screen grab
or a GLX stack is missing the tests are skipped with the reason; under ``CI=true`` they fail
instead (``.ci/run`` installs Xvfb and xdotool, which presses the keys).
"""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

SCRIPT = r"""
import json, os, sys, time
from PIL import ImageGrab
from snakemj.output.live import LiveSnake
from snakemj.output.viewer import run_viewer
from snakemj.params import Gait

out, marks, shots = sys.argv[1], (0.3, 10.0), {}

def grab(name):
    ImageGrab.grab(xdisplay=os.environ["DISPLAY"]).save(os.path.join(out, name + ".png"))

def on_frame(handle, controls):
    t = controls.snake.time
    for mark in marks:
        if t >= mark and mark not in shots:
            time.sleep(0.3)  # the viewer draws on its own thread: let it show this state
            grab(f"at{mark:g}")
            shots[mark] = {"time": t, "text": controls.text()}
    if len(shots) == len(marks) and "bare" not in shots:
        handle.clear_texts()
        handle.sync()
        time.sleep(0.5)
        grab("bare")  # the same state without the overlay
        shots["bare"] = True
        handle.close()

snake = LiveSnake(Gait.from_degrees(30, 60, 2))
end = run_viewer(snake, seconds=10.5, pace=2.0, on_frame=on_frame)
json.dump({"end": end, "shots": {f"{k:g}": v for k, v in shots.items() if k != "bare"}},
          open(os.path.join(out, "shots.json"), "w"))
"""


USER = r"""
import json, math, os, subprocess, sys, time
from snakemj.output.live import LiveSnake
from snakemj.output.viewer import run_viewer
from snakemj.params import Gait

out, seen = sys.argv[1], {}

def x(*args):
    subprocess.run(["xdotool", *args], check=True)

def on_frame(handle, controls):
    t, snake = controls.snake.time, controls.snake
    if t > 0.5 and "keys" not in seen:
        x("mousemove", "400", "300")
        for key in ("Up", "Right", "Prior"):  # Prior: Page Up
            x("key", key)
        time.sleep(0.3)  # the viewer's thread takes the keys; the next frame reads them
        seen["keys"] = True
    elif t > 1.0 and "target" not in seen:
        seen["target"] = [math.degrees(snake.target[0]), math.degrees(snake.target[1]),
                          snake.target[2]]
        seen["state"] = controls.text()[1]
        x("mousedown", "1")
        for k in range(10):  # a drag: motion with the button held
            x("mousemove", str(400 + 10 * k), str(300 + 5 * k))
            time.sleep(0.02)
        x("mouseup", "1")
    elif t > 1.5 and "dragged" not in seen:
        seen["dragged"] = controls.camera.following
        x("key", "Home")
        time.sleep(0.3)
    elif t > 2.0 and "home" not in seen:
        seen["home"] = controls.camera.following
        handle.close()

run_viewer(LiveSnake(Gait.from_degrees(30, 60, 2)), seconds=5.0, on_frame=on_frame)
json.dump(seen, open(os.path.join(out, "seen.json"), "w"))
"""


def _missing(reason: str) -> None:
    if os.environ.get("CI"):  # CI installs Xvfb (.ci/run): a skip there would hide a defect
        pytest.fail(reason)
    pytest.skip(reason)


@pytest.fixture(scope="module")
def display():
    """A virtual X display, ``:N``, for the module's tests."""
    if shutil.which("Xvfb") is None:
        _missing("no Xvfb to open a window on (apt-get install xvfb)")
    from PIL import features

    if not features.check("xcb"):
        _missing("Pillow has no XCB support to take a screenshot with")
    server = subprocess.Popen(["Xvfb", "-displayfd", "1", "-screen", "0", "1280x800x24",
                               "-nolisten", "tcp"], stdout=subprocess.PIPE,
                              stderr=subprocess.DEVNULL, text=True)
    number = server.stdout.readline().strip()
    if not number:
        server.kill()
        _missing("Xvfb did not start")
    yield f":{number}"
    server.terminate()
    server.wait(timeout=10)


def _env(display: str) -> dict:
    env = dict(os.environ, DISPLAY=display, MUJOCO_GL="glfw")
    env.pop("PYOPENGL_PLATFORM", None)
    env.pop("WAYLAND_DISPLAY", None)
    return env


def _run(args: list[str], display: str, timeout: float) -> subprocess.CompletedProcess:
    done = subprocess.run(args, env=_env(display), capture_output=True, text=True,
                          timeout=timeout, check=False)
    if done.returncode != 0 and ("GLFW" in done.stderr or "cannot open MuJoCo's viewer"
                                 in done.stderr or "GLX" in done.stderr):
        _missing(f"the viewer cannot open a window here: {done.stderr.strip().splitlines()[-1]}")
    assert done.returncode == 0, done.stderr
    return done


def _image(path) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB")).astype(int)


def snake_pixels(img: np.ndarray) -> np.ndarray:
    """(k, 2) row, column of the pixels of the links' green (0.18, 0.55, 0.34, lit)."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return np.argwhere((g - r > 40) & (g - b > 20) & (g > 60))


def test_the_snake_stays_in_the_frame_and_the_overlay_is_drawn(display, tmp_path):
    """At 0.3 s and after 10 s of simulated time (28 m travelled at 2.8 m/s) the snake's
    green fills a good part of the window, away from its edges; the overlay's text is drawn
    (its corner changes when it is cleared, with white text on the darkened box) and shows
    the figures."""
    _run([sys.executable, "-c", SCRIPT, str(tmp_path)], display, timeout=180)
    shots = json.loads((tmp_path / "shots.json").read_text())["shots"]
    assert shots["10"]["time"] >= 10.0
    for name in ("at0.3", "at10"):
        img = _image(tmp_path / f"{name}.png")
        lit = np.argwhere(img.sum(-1) > 30)  # the window (the rest of the screen is black)
        top, left = lit.min(0)
        bottom, right = lit.max(0)
        px = snake_pixels(img)
        assert len(px) > 2000, f"{name}: only {len(px)} snake pixels"
        row, col = px.mean(0)
        assert top + 0.2 * (bottom - top) < row < bottom - 0.2 * (bottom - top), name
        assert left + 0.2 * (right - left) < col < right - 0.2 * (right - left), name
    shown, bare = _image(tmp_path / "at10.png"), _image(tmp_path / "bare.png")
    corner = (slice(top + 5, top + 120), slice(left + 5, left + 400))
    white = (shown[corner] > 225).all(-1).sum()
    assert white > 200, f"{white} text pixels in the overlay's corner"
    assert shown[corner].mean() < bare[corner].mean() - 10  # the box darkens the floor
    text = shots["10"]["text"]
    assert "power" in text[0] and "W" in text[1] and "steady" in text[1]


def test_the_command_opens_a_window_and_exits_cleanly(display, tmp_path):
    """``snakemj view --seconds`` as a user runs it: status 0, no crash at exit."""
    front = tmp_path / "front.csv"
    front.write_text("alpha_deg,beta_deg,omega_rad_s,power_W,speed_m_s\n30,60,2,18.3,2.79\n")
    _run([sys.executable, "-m", "snakemj", "view", "--front", str(front), "--seconds", "0.5"],
         display, timeout=120)


def test_keys_and_mouse_as_a_user_presses_them(display, tmp_path):
    """Up, Right and Page Up pressed in the window raise alpha, beta and omega by a step and
    start a handover; a mouse drag takes the camera over, Home gives it back."""
    if shutil.which("xdotool") is None:
        _missing("no xdotool to press keys in the window with (apt-get install xdotool)")
    _run([sys.executable, "-c", USER, str(tmp_path)], display, timeout=120)
    seen = json.loads((tmp_path / "seen.json").read_text())
    assert seen["target"] == pytest.approx([33.0, 66.0, 2.5])
    assert "moving to the new gait" in seen["state"]
    assert seen["dragged"] is False and seen["home"] is True
