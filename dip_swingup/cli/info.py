"""``dip-swingup info`` and ``dip-swingup controllers``: the model, the environment, the catalog."""

from __future__ import annotations

import json

from dip_swingup.cli._common import PENDULUM_HELP, fail, strict_json


def _add_info_parser(sub):
    p = sub.add_parser("info", help="print the model parameters and environment settings")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--pendulum", metavar="NAME|FILE", help=PENDULUM_HELP)
    which.add_argument("--links", type=int,
                       help="an example N-link chain built from the paper's links")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    return p


def _run_info(args) -> int:
    import gymnasium as gym

    import dip_env  # noqa: F401  (registers the environment)
    from dip_env.model import PendulumParams, resolve_pendulum

    try:
        params = (PendulumParams.chain(args.links) if args.links is not None
                  else resolve_pendulum(args.pendulum))
    except ValueError as exc:
        return fail("info", f"--links: {exc}" if args.links is not None else exc)
    env = gym.make("DIPSwingUp-v0", pendulum=params)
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
        print(json.dumps(strict_json(info), indent=2, allow_nan=False))
        return 0
    print(f"Cart with {params.n_links} pendulum links (absolute angles from the downward vertical)")
    units = {"M": "kg", "m": "kg", "a": "m", "l": "m", "I": "kg m^2", "c": "N m s/rad"}
    for key, value in params.symbols().items():
        print(f"  {key:>3} = {value:g} {units[key[0]]}")
    print(f"  g = {params.gravity:g} m/s^2, |u| <= {params.force_limit:g} N, "
          f"|x| <= {params.track_half_length:g} m")
    print("Environment:")
    for key, value in settings.items():
        print(f"  {key}: {value}")
    return 0


def _add_controllers_parser(sub):
    p = sub.add_parser("controllers", help="list the benchmark's controllers: what each is, "
                                           "what it reads, which extra it needs (the catalog's, "
                                           "then those installed packages add)")
    p.add_argument("--json", action="store_true", help="print JSON instead of text")
    return p


def _run_controllers(args) -> int:
    from dip_swingup.catalog import CONTROLLERS, ENTRY_POINT_GROUP, entry_point_controllers

    listed = CONTROLLERS + entry_point_controllers()
    if args.json:
        print(json.dumps([info.to_dict() for info in listed], indent=2))
        return 0
    for info in listed:
        if info.reads is None:
            reads = "what it reads is not declared"
        else:
            reads = "reads " + (", ".join(info.reads) if info.reads else "nothing (open loop)")
        extra = f"; needs the '{info.extra}' extra" if info.extra else ""
        source = f"; from an entry point ({ENTRY_POINT_GROUP})" if info.source != "catalog" else ""
        print(f"{info.name:>16}: {info.summary}")
        print(f"{'':>16}  {reads}{extra}{source}")
    print(f"A controller of your own: --controllers my_pkg.my_module:MyController (a "
          f"dip_env.protocols.Controller class taking the scenario dict, or a factory function), "
          f"or an entry point of the group {ENTRY_POINT_GROUP}.")
    return 0
