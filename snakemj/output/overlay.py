"""The live viewer's figures and their text overlay: pure functions, no window.

:func:`readout` collects what the viewer shows from a :class:`~snakemj.output.live.LiveSnake`
(the gait, the last cycle's mean input power and forward speed, the cost of transport,
whether the gait is steady) and :func:`overlay_text` formats it as the two columns of the
viewer's text overlay (labels, values). A front's gait (``--front``) is shown with the
power and speed its file lists beside the live ones.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import pathlib

import numpy as np

from snakemj.output.live import GAIT_STEPS, LiveSnake
from snakemj.output.tables import read_gait_table
from snakemj.params import ParameterError

KEY_HELP = (f"Up/Down alpha +-{math.degrees(GAIT_STEPS[0]):g} deg, Right/Left beta "
            f"+-{math.degrees(GAIT_STEPS[1]):g} deg, PgUp/PgDn omega +-{GAIT_STEPS[2]:g} rad/s",
            "F10/F9 next/previous front gait, Home: camera follows")


@dataclasses.dataclass(frozen=True)
class FrontGait:
    """One gait of a front file and the figures the file lists for it."""

    gait: np.ndarray  # (3,) alpha rad, beta rad, omega rad/s
    power: float  # W, the file's power_W (NaN where it has none)
    speed: float  # m/s, the file's speed_m_s (NaN where it has none)
    line: int  # line of the file


@dataclasses.dataclass(frozen=True)
class Readout:
    """What the overlay shows at one moment."""

    time: float  # s, simulated time
    gait: np.ndarray  # (3,) the reference's gait now, rad, rad, rad/s
    target: np.ndarray  # (3,) the gait it moves to
    state: str  # handover | measuring | settling | steady
    cycles: int  # cycles measured on the present gait
    power: float  # W, mean input power over the last cycle (NaN before the first)
    speed: float  # m/s, forward speed over the last cycle (NaN before the first)
    cost_of_transport: float  # P / (n m g |v|) (NaN before the first cycle)
    following: bool  # whether the camera follows the snake
    front: FrontGait | None = None  # the front gait chosen last, if any
    front_index: int = -1  # its index in the front (0-based)
    front_size: int = 0  # gaits in the front


def readout(snake: LiveSnake, *, following: bool = True, front: tuple[FrontGait, ...] = (),
            front_index: int = -1) -> Readout:
    """The overlay's figures of ``snake`` now (the last whole cycle of the present gait)."""
    fig = snake.figures
    nan = float("nan")
    if snake.in_handover or not np.array_equal(snake.target, snake.handover.new):
        state = "handover"
    elif fig is None:
        state = "measuring"
    else:
        state = "steady" if snake.steady else "settling"
    chosen = front[front_index] if 0 <= front_index < len(front) else None
    return Readout(time=snake.time, gait=snake.gait.copy(), target=snake.target.copy(),
                   state=state, cycles=len(snake.cycles),
                   power=nan if fig is None else fig.power,
                   speed=nan if fig is None else fig.speed,
                   cost_of_transport=nan if fig is None else fig.cost_of_transport,
                   following=following, front=chosen, front_index=front_index,
                   front_size=len(front))


def _gait_text(g: np.ndarray) -> str:
    return (f"alpha {math.degrees(g[0]):.1f} deg  beta {math.degrees(g[1]):.1f} deg  "
            f"omega {g[2]:.2f} rad/s")


def _number(value: float, unit: str, digits: int = 4) -> str:
    return "-" if not math.isfinite(value) else f"{value:.{digits}g} {unit}".rstrip()


STATE_TEXT = {
    "handover": "moving to the new gait",
    "measuring": "measuring the first cycle",
    "settling": "settling",
    "steady": "steady",
}


def overlay_text(r: Readout) -> tuple[str, str]:
    """The overlay's two columns, labels and values, one line each (newline-separated).

    Power, speed and cost of transport are the last whole cycle's, to 4 significant digits.
    """
    rows = [("gait", _gait_text(r.gait))]
    if not np.allclose(r.target, r.gait):
        rows.append(("target", _gait_text(r.target)))
    listed = ("", "") if r.front is None else (
        f"   listed {_number(r.front.power, 'W')}", f"   listed {_number(r.front.speed, 'm/s')}")
    rows += [
        ("power (last cycle)", _number(r.power, "W") + listed[0]),
        ("speed (last cycle)", _number(r.speed, "m/s") + listed[1]),
        ("cost of transport", _number(r.cost_of_transport, "")),
        ("state", STATE_TEXT[r.state] + (f" ({r.cycles} cycles)" if r.cycles else "")),
    ]
    if r.front is not None:
        rows.append((f"front gait {r.front_index + 1}/{r.front_size}",
                     f"{_gait_text(r.front.gait)} (line {r.front.line})"))
    elif r.front_size:
        rows.append(("front", f"{r.front_size} gaits: F10 next, F9 previous"))
    rows += [("time", f"{r.time:.2f} s"),
             ("camera", "follows the snake" if r.following else "free (Home: follow)"),
             ("keys", KEY_HELP[0]), ("", KEY_HELP[1])]
    return "\n".join(k for k, _ in rows), "\n".join(v for _, v in rows)


def overlay_value(text: tuple[str, str], label: str) -> float:
    """The number the overlay shows beside ``label`` (NaN for '-').

    Raises:
        KeyError: if no line of the overlay starts with ``label``.
    """
    for key, value in zip(text[0].split("\n"), text[1].split("\n")):
        if key.startswith(label):
            first = value.split()[0]
            return float("nan") if first == "-" else float(first)
    raise KeyError(label)


def read_front(path: pathlib.Path | str) -> tuple[FrontGait, ...]:
    """The gaits of a front (or any gait) CSV, with its ``power_W`` and ``speed_m_s`` columns.

    Raises:
        ParameterError: if the file cannot be read, lacks a gait column, or has no valid gait.
    """
    path = pathlib.Path(path)
    table = read_gait_table(path)
    if not len(table.gaits):
        raise ParameterError(f"{path}: no gait within the bounds (alpha 3-90 deg, beta 6-180 "
                             f"deg, omega 0.5-5 rad/s) to show")
    rows = csv.DictReader(io.StringIO(path.read_text(encoding="utf-8-sig"), newline=""))
    names = {(h or "").strip().lower(): h for h in rows.fieldnames or []}
    listed = {}
    for row in rows:
        listed[rows.line_num] = tuple(_float(row.get(names.get(c, ""), ""))
                                      for c in ("power_w", "speed_m_s"))
    return tuple(FrontGait(gait=g, power=listed.get(int(line), (math.nan,) * 2)[0],
                           speed=listed.get(int(line), (math.nan,) * 2)[1], line=int(line))
                 for g, line in zip(table.gaits, table.lines))


def _float(text: str | None) -> float:
    try:
        return float(text)
    except (TypeError, ValueError):
        return float("nan")

