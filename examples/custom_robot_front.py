"""The power-speed front of a custom robot: four links, lighter, on a coarse grid.

Uses the perfect-tracking (kinematic) model, which agrees with MuJoCo's closed loop within
about 0.1 % at the grid's front and takes seconds; pass --backend mujoco for the real thing.
Writes the front as CSV (the vocabulary ``snakemj evaluate --gaits`` reads back).

Run: python examples/custom_robot_front.py [--out front.csv] [--backend mujoco]
"""

import argparse
import tempfile
from pathlib import Path

from snakemj import GridSpec, Robot, compute_grid, front_indices
from snakemj.engine.evaluation import RESULT_COLUMNS
from snakemj.files import atomic_write_text
from snakemj.output.tables import format_rows, grid_rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("custom_front.csv"))
    parser.add_argument("--backend", choices=("kinematic", "mujoco"), default="kinematic")
    args = parser.parse_args()
    robot = Robot(n_links=4, mass=0.5, c_t=0.1, c_n=5.0)
    spec = GridSpec(alpha_step_deg=15.0, beta_step_deg=30.0, omega_step=1.5)
    with tempfile.TemporaryDirectory() as cache:
        data = compute_grid(spec, robot, cache_dir=cache, backend=args.backend)
    front = front_indices(data.power.ravel(), data.speed.ravel())  # sorted by speed
    rows = [grid_rows(data)[i] for i in front]
    atomic_write_text(args.out, format_rows(rows, RESULT_COLUMNS))
    print(f"{spec.size} gaits of a {robot.n_links}-link robot; {len(rows)} on the front, "
          f"{rows[0]['speed_m_s']:.3g}-{rows[-1]['speed_m_s']:.3g} m/s; written to {args.out}")


if __name__ == "__main__":
    main()
