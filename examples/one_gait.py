"""One gait from Python: MuJoCo's closed loop on both grounds against the analytic model.

Run: python examples/one_gait.py
"""

from snakemj import Gait, Robot, evaluate


def main() -> None:
    gait = Gait.from_degrees(30.0, 60.0, 2.0)  # alpha deg, beta deg, omega rad/s
    robot = Robot(friction="sliding")
    for label, options in (("mujoco, contact ground", dict(ground="contact")),
                           ("mujoco, viscous ground", dict(ground="viscous")),
                           ("kinematic (eq. 4)", dict(backend="kinematic"))):
        result = evaluate(gait, robot, **options)
        print(f"{label:24s} power {result.power[0]:8.4f} W   speed {result.speed[0]:.4f} m/s   "
              f"{result.status[0]}")


if __name__ == "__main__":
    main()
