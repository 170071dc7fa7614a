"""Open-loop policy search with CMA-ES through the environment, beside the serpenoid front.

The policy is a travelling wave with a third harmonic,
phi_j(t) = a1 sin(omega t + j beta) + a3 sin(3 (omega t + j beta) + psi), five numbers that
the serpenoid (a3 = 0) is a special case of. For each weight w of the environment's
reward (forward speed - w * mean input power), CMA-ES (the ``cma`` package: ``pip install
"snakemj[learn]"``) maximises the mean reward over one whole cycle, played through
``SnakeEnv`` from the serpenoid's orbit after half a cycle of settling. Each optimum is placed on
the power-speed plane beside the serpenoid reference front, with the power excess over
the front at its speed; a video shows the best gait.

Run: python examples/learn_gait_cma.py [--weights 0.05 0.1 0.3] [--iterations 15]
[--popsize 8] [--out learned] [--no-video]
"""

import argparse
import math
from pathlib import Path

import cma
import numpy as np

from snakemj import Setup
from snakemj.envs import EnvConfig, SnakeEnv
from snakemj.output import gl

FRONT = Path(__file__).resolve().parents[1] / "renders/paper/fronts/sliding_reference.csv"
STEPS_PER_CYCLE = 64  # control steps per period
# Search box: a1 rad, beta rad, omega rad/s (the serpenoid's bounds), a3 rad, psi rad.
LOWER = np.array([math.radians(3), math.radians(6), 0.5, -0.3, -math.pi])
UPPER = np.array([math.radians(90), math.radians(180), 5.0, 0.3, math.pi])
START = np.array([math.radians(25), math.radians(60), 2.0, 0.0, 0.0])  # the serpenoid optimum


def wave(x: np.ndarray, t: float, n: int) -> np.ndarray:
    """(n-1,) rad, the policy's joint angles at time t for parameters x (5,)."""
    a1, beta, omega, a3, psi = x
    phase = omega * t + beta * np.arange(n - 1)
    return a1 * np.sin(phase) + a3 * np.sin(3 * phase + psi)


def play(x: np.ndarray, setup: Setup, weight: float, *, frames: list | None = None) -> dict:
    """Mean reward, speed (m/s) and power (W) over the cycle after half a cycle of settling."""
    period = 2 * math.pi / x[2]
    config = EnvConfig(control_dt=period / STEPS_PER_CYCLE, power_weight=weight, horizon=1e3,
                       max_angle=math.radians(120))
    env = SnakeEnv(setup, config, render_mode="rgb_array" if frames is not None else None)
    n = setup.robot.n_links
    _, info = env.reset(options={"gait": x[:3]})
    rewards, speed, power = [], [], []
    for k in range(STEPS_PER_CYCLE * 3 // 2):
        action = wave(x, info["time_s"] + config.control_dt, n) / config.max_angle
        _, reward, terminated, _, info = env.step(action.astype(np.float32))
        if terminated:
            return {"reward": -1e3, "speed": math.nan, "power": math.nan}
        if k >= STEPS_PER_CYCLE // 2:
            rewards.append(reward), speed.append(info["forward_speed_m_s"])
            power.append(info["power_W"])
        if frames is not None and k % 2 == 0:
            frames.append(env.render())
    env.close()
    return {"reward": float(np.mean(rewards)), "speed": float(np.mean(speed)),
            "power": float(np.mean(power))}


def search(setup: Setup, weight: float, *, iterations: int, popsize: int, seed: int) -> np.ndarray:
    """The best parameters (5,) CMA-ES finds in ``iterations`` generations."""
    es = cma.CMAEvolutionStrategy((START - LOWER) / (UPPER - LOWER), 0.15,
                                  {"bounds": [0, 1], "popsize": popsize, "seed": seed,
                                   "verbose": -9})
    for _ in range(iterations):
        unit = es.ask()
        es.tell(unit, [-play(LOWER + u * (UPPER - LOWER), setup, weight)["reward"] for u in unit])
    return LOWER + es.result.xbest * (UPPER - LOWER)


def front_power(speed: float) -> float:
    """W, the serpenoid reference front's power at ``speed`` (linear in between its points)."""
    data = np.genfromtxt(FRONT, delimiter=",", names=True)
    order = np.argsort(data["speed_m_s"])
    return float(np.interp(speed, data["speed_m_s"][order], data["power_W"][order]))


def plot(rows: list[dict], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = np.genfromtxt(FRONT, delimiter=",", names=True)
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(data["speed_m_s"], data["power_W"], ".", ms=2, color="0.5",
            label="serpenoid reference front")
    ax.plot([r["speed"] for r in rows], [r["power"] for r in rows], "o", color="C3",
            label="CMA-ES, wave with 3rd harmonic")
    for r in rows:
        ax.annotate(f"w={r['weight']:g}", (r["speed"], r["power"]), textcoords="offset points",
                    xytext=(5, -10), fontsize=8)
    ax.set(xlabel="forward speed (m/s)", ylabel="mean input power (W)", yscale="log")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", type=float, nargs="+", default=[0.05, 0.1, 0.3],
                        help="power weights w, (m/s)/W")
    parser.add_argument("--iterations", type=int, default=15)
    parser.add_argument("--popsize", type=int, default=8)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("learned"))
    parser.add_argument("--no-video", action="store_true")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    setup = Setup()  # sliding snake, contact ground: the reference front's model
    rows = []
    for weight in args.weights:
        x = search(setup, weight, iterations=args.iterations, popsize=args.popsize,
                   seed=args.seed)
        scores = play(x, setup, weight)
        excess = scores["power"] / front_power(scores["speed"]) - 1
        rows.append({"weight": weight, **scores, "excess": excess, "x": x})
        print(f"w {weight:g} (m/s)/W: a1 {math.degrees(x[0]):.1f} deg, beta "
              f"{math.degrees(x[1]):.1f} deg, omega {x[2]:.2f} rad/s, a3 "
              f"{math.degrees(x[3]):.1f} deg, psi {x[4]:.2f} rad -> speed "
              f"{scores['speed']:.3f} m/s, power {scores['power']:.3f} W, "
              f"{100 * excess:+.1f} % power against the serpenoid front at that speed")
    with open(args.out / "learned_gaits.csv", "w") as f:
        f.write("weight,a1_deg,beta_deg,omega_rad_s,a3_deg,psi_rad,speed_m_s,power_W,"
                "front_excess\n")
        for r in rows:
            a1, b, w, a3, psi = r["x"]
            f.write(f"{r['weight']:g},{math.degrees(a1):.4f},{math.degrees(b):.4f},{w:.5f},"
                    f"{math.degrees(a3):.4f},{psi:.5f},{r['speed']:.6g},{r['power']:.6g},"
                    f"{r['excess']:.5f}\n")
    plot(rows, args.out / "learned_front.png")
    print(f"wrote {args.out / 'learned_gaits.csv'} and {args.out / 'learned_front.png'}")
    if not args.no_video:
        try:
            gl.choose_backend()
        except gl.RenderBackendError as exc:
            print(f"no video: {exc}")
            return
        import imageio.v3 as iio

        best = max(rows, key=lambda r: r["speed"])
        frames: list = []
        play(best["x"], setup, best["weight"], frames=frames)
        fps = STEPS_PER_CYCLE / (2 * math.pi / best["x"][2]) / 2
        iio.imwrite(args.out / "learned_gait.gif", np.stack(frames), duration=1000 / fps, loop=0)
        print(f"wrote {args.out / 'learned_gait.gif'}: {len(frames)} frames")


if __name__ == "__main__":
    main()
