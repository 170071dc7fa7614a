"""A short video of one gait, rendered off-screen (EGL or OSMesa on Linux, CGL on macOS).

Run: python examples/gait_video.py [--out gait.gif] [--seconds 2]
"""

import argparse
from pathlib import Path

from snakemj import Gait, Robot, render_gait


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("gait.gif"), help=".gif or .mp4")
    parser.add_argument("--seconds", type=float, default=2.0, help="simulated time, s")
    args = parser.parse_args()
    info = render_gait(Gait.from_degrees(25.0, 70.0, 2.0), Robot(friction="rolling"),
                       seconds=args.seconds, fps=10.0, size=(320, 180), out=args.out)
    print(f"wrote {info.path}: {info.frames} frames ({info.gl_backend}); "
          f"speed {info.speed:.3f} m/s, power {info.power:.3f} W")


if __name__ == "__main__":
    main()
