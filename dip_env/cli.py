"""The ``dip-swingup`` command line: thin wrappers over the package's functions.

Each subcommand has an ``_add_<name>_parser(subparsers)`` that declares its
arguments and a ``_run_<name>(args) -> int`` that does the work and returns the
exit code. Heavy imports happen inside the runners so ``dip-swingup --help`` is
quick.
"""

from __future__ import annotations

import argparse
import json
import sys

__all__ = ["main"]


# --- info -----------------------------------------------------------------------------
def _add_info_parser(sub):
    p = sub.add_parser("info", help="print the model parameters and environment settings")
    p.add_argument("--links", type=int, default=2, help="number of links N (default 2)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    return p


def _run_info(args) -> int:
    import gymnasium as gym

    import dip_env  # noqa: F401  (registers the environment)
    from dip_env.model import PendulumParams

    params = PendulumParams.chain(args.links) if args.links != 2 else PendulumParams()
    env = gym.make("DIPSwingUp-v0", n_links=args.links)
    try:
        base = env.unwrapped
        settings = {
            "env_id": env.spec.id,
            "control_period_s": base.dt,
            "physics_timestep_s": float(base.model.opt.timestep),
            "integrator": "RK4",
            "max_episode_steps": env.spec.max_episode_steps,
            "observation_shape": list(env.observation_space.shape),
            "action_low_N": float(env.action_space.low[0]),
            "action_high_N": float(env.action_space.high[0]),
        }
    finally:
        env.close()
    info = {"params": params.to_dict(), "symbols": params.symbols(), "env": settings}
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    print(f"Cart with {params.n_links} pendulum links (absolute angles from the downward vertical)")
    for key, value in params.symbols().items():
        print(f"  {key:>3} = {value:g}")
    print(f"  g = {params.gravity:g} m/s^2, |u| <= {params.force_limit:g} N, "
          f"|x| <= {params.track_half_length:g} m")
    print("Environment:")
    for key, value in settings.items():
        print(f"  {key}: {value}")
    return 0


_COMMANDS = {
    "info": (_add_info_parser, _run_info),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dip-swingup",
        description="Optimal swing-up of a double inverted pendulum on a cart.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add_parser, _ in _COMMANDS.values():
        add_parser(sub)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    _, run = _COMMANDS[args.command]
    return run(args)


if __name__ == "__main__":
    sys.exit(main())
