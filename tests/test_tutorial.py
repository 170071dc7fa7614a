"""docs/your-robot.md runs as written: its Python blocks in order, in a fresh folder.

The whole run (MuJoCo optimisation at three speeds, a front, a plot and a video) takes
about half a minute, so it is slow; the default run checks that the blocks compile and
that the commands parse with the current command line.
"""

import os
import re
import shlex
from pathlib import Path

import pytest

from snakemj.cli import build_parser
from snakemj.output import gl

PAGE = Path(__file__).resolve().parents[1] / "docs" / "your-robot.md"


def _blocks(kind: str) -> list[str]:
    return re.findall(rf"```{kind}\n(.*?)```", PAGE.read_text(), re.S)


def test_blocks_compile_and_commands_parse() -> None:
    blocks = _blocks("python")
    assert len(blocks) == 3
    for block in blocks:
        compile(block, str(PAGE), "exec")
    commands = [ln for ln in "".join(_blocks("sh")).splitlines() if ln.startswith("snakemj ")]
    assert len(commands) == 2
    for line in commands:
        build_parser().parse_args(shlex.split(line)[1:])


@pytest.mark.slow
def test_the_page_runs(tmp_path, monkeypatch) -> None:
    try:
        gl.choose_backend()
    except gl.RenderBackendError as exc:
        if os.environ.get("CI"):
            pytest.fail(f"no OpenGL back-end on CI: {exc}")
        pytest.skip(f"no OpenGL back-end: {exc}")
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    for block in _blocks("python"):
        exec(compile(block, str(PAGE), "exec"), scope)  # noqa: S102 - the page's own code
    best = scope["best"]
    assert list(best.status) == ["ok"] * 3
    assert (best.power <= best.grid_power).all()
    assert (tmp_path / "power_speed.png").stat().st_size > 0
    assert (tmp_path / "gait.mp4").stat().st_size > 0
