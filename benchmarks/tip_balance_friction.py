"""Where the triple's balance loses its precision: the joint-friction limit cycle (issue 11).

``tvlqr-adaptive`` holds the triple after t_f with a median residual of about 0.05 rad,
half the 0.1 rad success bound, and most of the balance failures on ``tip-realistic`` are
excursions past that bound. This script isolates the cause on the balance alone: the
catalog's N = 3 balance LQR (``controllers/tuned/tip/tvlqr.yaml``, 5 ms period) fed the
*true* state of the nominal triple in MuJoCo, started 0.01 rad off upright on every link,
for 8 s; the residual is the RMS over the last 2 s of the largest link's upright error,
as the benchmark measures it. Four measurements:

``placement``
    Coulomb friction (``joint_friction``, N m) on one joint at a time, on all three, and
    at other levels: which joint makes the cycle, and how its size grows with the level.
``damping``
    The closed loop's spectral radius (per 5 ms step) with viscous damping (N m s/rad)
    added to one joint of the design model: the describing-function view, in which
    Coulomb friction of amplitude-dependent equivalent damping 4 F / (pi A omega) settles
    where the loop turns unstable.
``robust_gain``
    The smallest largest spectral radius over a family of joint-3 damping levels (0 up
    to ``top``, with joint 2 at 0, 0.01 and 0.03 added) that a local search over static
    gains reaches from the LQR gain (BFGS on the largest radius, continued from one
    ``top`` to the next). Below 1 means one static gain is stable over the whole range.
``dither``
    A square-wave dither of 100 Hz (alternating every 5 ms period) added to the force,
    with perfect state feedback and with the state fed back through tip-realistic's
    sensor noise (1 mm, 2 mrad, rates 0.02), and that noise without friction as the
    floor; the noisy rows are the mean over ``NOISE_SEEDS`` noise seeds.

Run (about 30 s on one core)::

    .venv/bin/python benchmarks/tip_balance_friction.py --json benchmarks/results/tip_balance_friction.json
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
from pathlib import Path

import numpy as np
from scipy.optimize import minimize

from controllers.tracking.lqr import balance_lqr, closed_loop_radii, damped_upright
from controllers.tracking.tvlqr import TVLQRSettings
from dip_env.env import DIPSwingUpEnv
from dip_env.model import ChainDynamics, resolve_pendulum, upright_error

DT = 0.005
SECONDS = 8.0
WINDOW = 2.0
START_OFFSET = 0.01
SENSOR_NOISE = (0.001, 0.002, 0.02)  # tip-realistic: cart (m), angles (rad), rates
NOISE_SEEDS = 3


def balance_gain(params) -> np.ndarray:
    """The catalog's N = 3 balance LQR gain, shape (8,)."""
    Q, R = TVLQRSettings.for_pendulum(params).weights(params.n_links)
    return balance_lqr(ChainDynamics(params), Q, R, DT).K


def balance_run(params, gain, *, joint_friction=0.0, dither=0.0, noise=(0.0, 0.0, 0.0),
                seed=0) -> dict:
    """Residual (rad) and largest link rate (rad/s) over the last ``WINDOW`` s of the balance.

    Returns
    -------
    dict
        ``residual`` (rad) and ``peak_rate`` (rad/s).

    Parameters
    ----------
    params : PendulumParams
    gain : ndarray, shape (2(N+1),)
        u = -gain @ (x - x_upright), from the true state plus ``noise``.
    joint_friction : float or sequence of float, length N
        Coulomb friction of each hinge (N m).
    dither : float
        Amplitude (N) of the 100 Hz square wave added to the force.
    noise : (float, float, float)
        Standard deviations of the Gaussian noise on the cart position (m), the angles
        (rad) and every rate, drawn from ``seed``.
    """
    n = params.n_links
    env = DIPSwingUpEnv(pendulum=params, control_period=DT, joint_friction=joint_friction)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    upright = ChainDynamics(params).upright_state
    x = upright.copy()
    x[1:1 + n] += START_OFFSET
    env.set_state(x)
    std = np.r_[noise[0], [noise[1]] * n, [noise[2]] * (n + 1)]
    steps, window = int(round(SECONDS / DT)), int(round(WINDOW / DT))
    worst, rates = np.zeros(steps), np.zeros(steps)
    for k in range(steps):
        measured = env.state() + std * rng.standard_normal(std.size)
        force = -float(gain @ (measured - upright)) + (dither if k % 2 == 0 else -dither)
        env.step(np.array([force]))
        state = env.state()
        worst[k] = upright_error(state[1:1 + n]).max()
        rates[k] = np.abs(state[2 + n:]).max()
    env.close()
    return {"residual": float(np.sqrt(np.mean(worst[-window:] ** 2))),
            "peak_rate": float(rates[-window:].max())}


def placement(params, gain) -> list[dict]:
    cases = {"none": 0.0, "joint 1": [0.005, 0, 0], "joint 2": [0, 0.005, 0],
             "joint 3": [0, 0, 0.005], "joints 2 and 3": [0, 0.005, 0.005],
             "all, 0.001": 0.001, "all, 0.005 (tip-realistic)": 0.005, "all, 0.02": 0.02}
    return [{"friction": name, **balance_run(params, gain, joint_friction=value)}
            for name, value in cases.items()]


def damping(params, gain) -> list[dict]:
    dynamics = ChainDynamics(params)
    rows = []
    for joint in range(params.n_links):
        for added in (0.0, 0.03, 0.1, 0.3, 1.0, 10.0):
            extra = np.zeros(params.n_links)
            extra[joint] = added
            Ad, Bd = damped_upright(dynamics, extra, DT)
            rows.append({"joint": joint + 1, "added_damping": added,
                         "spectral_radius": float(closed_loop_radii(gain, Ad[None], Bd[None])[0])})
    return rows


def robust_gain(params, gain, tops=(0.05, 0.1, 0.2, 0.5, 1.0, 10.0)) -> list[dict]:
    dynamics = ChainDynamics(params)
    scale = np.abs(gain)
    z = np.zeros_like(gain)
    rows = []
    for top in tops:
        levels3 = [0.0, *np.geomspace(0.01, top, 6)]
        systems = [damped_upright(dynamics, (0.0, d2, d3), DT)
                   for d2, d3 in itertools.product((0.0, 0.01, 0.03), levels3)]
        family = np.array([a for a, _ in systems]), np.array([b for _, b in systems])

        def largest(z, family=family):
            return closed_loop_radii(gain + z * scale, *family).max()

        lqr_radius = float(closed_loop_radii(gain, *family).max())
        for _ in range(2):
            z = minimize(largest, z, method="BFGS", options={"maxiter": 600, "gtol": 1e-12}).x
        rows.append({"top": top, "lqr_largest_radius": lqr_radius,
                     "searched_largest_radius": float(largest(z))})
        print(f"  robust gain, joint-3 damping up to {top}: LQR {lqr_radius:.4f}, "
              f"searched {rows[-1]['searched_largest_radius']:.4f}", flush=True)
    return rows


def dither(params, gain) -> list[dict]:
    rows = []
    for label, friction, noise in (("friction, perfect state", 0.005, (0.0, 0.0, 0.0)),
                                   ("friction, sensor noise", 0.005, SENSOR_NOISE),
                                   ("no friction, sensor noise", 0.0, SENSOR_NOISE)):
        seeds = range(NOISE_SEEDS) if any(noise) else range(1)
        for amplitude in (0.0, 6.0, 12.0, 20.0, 30.0):
            runs = [balance_run(params, gain, joint_friction=friction, dither=amplitude,
                                noise=noise, seed=seed) for seed in seeds]
            rows.append({"case": label, "dither": amplitude, "seeds": len(runs),
                         "residual": float(np.mean([r["residual"] for r in runs])),
                         "peak_rate": float(np.max([r["peak_rate"] for r in runs]))})
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pendulum", default="tip")
    parser.add_argument("--json", default=None, help="write the measurements to this JSON file")
    args = parser.parse_args(argv)
    params = resolve_pendulum(args.pendulum)
    gain = balance_gain(params)
    result = {"command": "python benchmarks/tip_balance_friction.py", "pendulum": args.pendulum,
              "gain": gain.tolist()}
    for name, measure in (("placement", placement), ("damping", damping),
                          ("robust_gain", robust_gain), ("dither", dither)):
        result[name] = measure(params, gain)
        for row in result[name]:
            print(name, {k: round(v, 4) if isinstance(v, float) else v for k, v in row.items()},
                  flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
