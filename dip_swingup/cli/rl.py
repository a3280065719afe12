"""``dip-swingup train-rl`` and ``dip-swingup eval-rl``: the Stable-Baselines3 baseline (the ``rl`` extra)."""

from __future__ import annotations

from dip_swingup.cli._common import fail, write_json


def _add_train_rl_parser(sub):
    p = sub.add_parser("train-rl", help="train a Stable-Baselines3 policy (SAC, TQC or PPO)")
    p.add_argument("--algo", choices=("sac", "tqc", "ppo"), default="sac",
                   help="algorithm (default sac)")
    p.add_argument("--steps", type=int, help="environment steps (default: the YAML's n_timesteps)")
    p.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    p.add_argument("--out", default=None, help="output directory (default runs/<algo>_seed<S>)")
    p.add_argument("--hyperparams", metavar="YAML",
                   help="hyperparameter file, or the name of a shipped one such as sac_lab "
                   "(default: controllers/rl/hyperparams/<algo>.yml)")
    p.add_argument("--scenario", metavar="NAME|FILE",
                   help="train with domain randomisation over this robustness scenario (a "
                   "family such as lab): every episode a rig drawn as the benchmark draws a "
                   "trial (default: the hyperparameters' env.scenario; none in sac.yml, lab "
                   "in sac_lab.yml)")
    p.add_argument("--pendulum", metavar="NAME|FILE",
                   help="the pendulum to train on: a shipped name (dip, tip) or a YAML/JSON "
                   "parameter file (default: the hyperparameters' env.pendulum, dip in the "
                   "shipped files)")
    p.add_argument("--max-minutes", type=float,
                   help="wall-clock budget: stop after this many minutes, keeping the best models")
    p.add_argument("--tensorboard", action="store_true", help="also log to <out>/tensorboard")
    p.add_argument("--no-progress-bar", action="store_true", help="hide SB3's progress bar")
    return p


def _run_train_rl(args) -> int:
    try:
        from controllers.rl import train

        if args.steps is not None and args.steps < 1:
            raise ValueError(f"--steps must be a positive integer, got {args.steps}")
        if args.max_minutes is not None and not args.max_minutes > 0:
            raise ValueError(f"--max-minutes must be positive, got {args.max_minutes}")
        out = args.out or f"runs/{args.algo}_seed{args.seed}"
        config = train(args.algo, steps=args.steps, seed=args.seed, out=out,
                       tensorboard=args.tensorboard, hyperparams=args.hyperparams,
                       pendulum=args.pendulum, scenario=args.scenario,
                       max_seconds=None if args.max_minutes is None else 60 * args.max_minutes,
                       progress_bar=not args.no_progress_bar)
    except (ImportError, ValueError) as exc:
        return fail("train-rl", exc)
    family = config["env"].get("scenario")
    print(f"{args.algo} on pendulum '{config['env']['pendulum']['name']}'"
          + (f", rigs of '{family['name']}'" if family else "") + ": "
          f"{config['timesteps']} steps in {config['wall_seconds']:.0f} s "
          f"({config['steps_per_second']:.0f} steps/s); policy in {out}")
    return 0


def _add_eval_rl_parser(sub):
    p = sub.add_parser("eval-rl", help="success rate of an RL policy on the benchmark swing-up")
    p.add_argument("--model", help="policy directory or its model.zip (default: the committed policy)")
    p.add_argument("--episodes", type=int, default=100, help="seeded episodes (default 100)")
    p.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    p.add_argument("--scenario", default="nominal",
                   help="scenario name or file (default nominal)")
    p.add_argument("--pendulum", metavar="NAME|FILE",
                   help="the pendulum, replacing the scenario's: a shipped name (dip, tip) or a "
                   "YAML/JSON parameter file (default: the policy's own; a policy runs only on "
                   "the pendulum it was trained on)")
    p.add_argument("--jobs", type=int, default=1, help="parallel workers (default 1)")
    p.add_argument("--json", metavar="FILE", help="write the summary as JSON")
    return p


def _run_eval_rl(args) -> int:
    try:
        from controllers.rl import evaluate, load_policy_controller
        from dip_env.bench import load_scenario, with_pendulum

        if args.episodes < 1:
            raise ValueError(f"--episodes must be a positive integer, got {args.episodes}")
        controller = load_policy_controller(args.model)
        # The policy's own pendulum by default, so that a policy trained on another
        # pendulum runs on the shipped scenarios without naming it again.
        pendulum = args.pendulum or {"name": controller.pendulum_name,
                                     **controller.pendulum.to_dict()}
        scenario = with_pendulum(load_scenario(args.scenario), pendulum)
        summary = evaluate(controller, episodes=args.episodes, seed=args.seed,
                           scenario=scenario, n_jobs=args.jobs)
    except (ImportError, ValueError) as exc:
        return fail("eval-rl", exc)
    summary["model"] = str(args.model) if args.model else "committed (controllers/rl/policies/sac_dip)"
    swing_up = summary["swing_up_time_mean"]
    print(f"RL policy on '{summary['scenario']}' with pendulum '{summary['pendulum']}': "
          f"{summary['successes']}/{summary['trials']} = "
          f"{summary['success_rate']:.3f} [{summary['ci_low']:.3f}, {summary['ci_high']:.3f}], "
          f"J_mean {summary['J_mean']:.2f} N^2 s, max force {summary['max_force_mean']:.1f} N, "
          + (f"swing-up time {swing_up:.2f} s" if swing_up is not None else "never balanced"))
    if args.json:
        write_json(args.json, summary)
    return 0
