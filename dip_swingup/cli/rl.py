"""``dip-swingup train-rl`` and ``dip-swingup eval-rl``: the RL baseline (the ``rl`` extra).

``train-rl --algo`` chooses the trainer: ``sac``, ``tqc``, ``ppo`` (PyTorch:
Stable-Baselines3, sb3-contrib) or ``sbx-sac``, ``sbx-tqc``, ``sbx-crossq``,
``sbx-droq`` (JAX: SBX); their speeds on this machine are in ``docs/design/rl.md``.
"""

from __future__ import annotations

from dip_swingup.cli._common import add_imperfections_option, fail, on_pendulum, write_json

#: The trainers of ``train-rl --algo`` (:data:`controllers.rl.config.ALGORITHMS`, which
#: this module does not import so that the command line starts without the extra).
ALGOS = ("sac", "tqc", "ppo", "sbx-sac", "sbx-tqc", "sbx-crossq", "sbx-droq")


def _add_train_rl_parser(sub):
    p = sub.add_parser("train-rl", help="train an RL policy (SB3: SAC, TQC, PPO; SBX on JAX: "
                       "SAC, TQC, CrossQ, DroQ)")
    p.add_argument("--algo", choices=ALGOS, default=None,
                   help="trainer: sac, tqc, ppo (PyTorch, Stable-Baselines3) or sbx-sac, "
                   "sbx-tqc, sbx-crossq, sbx-droq (JAX, SBX) (default: the hyperparameter "
                   "file's algo, else sac)")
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
    p.add_argument("--n-envs", type=int, metavar="N",
                   help="training env copies (default: the file's n_envs, 1 for the off-policy "
                   "files); the gradient steps per env step stay the file's")
    p.add_argument("--max-minutes", type=float,
                   help="wall-clock budget: stop after this many minutes, keeping the best models")
    p.add_argument("--tensorboard", action="store_true", help="also log to <out>/tensorboard")
    p.add_argument("--no-progress-bar", action="store_true", help="hide SB3's progress bar")
    return p


def _run_train_rl(args) -> int:
    try:
        from controllers.rl import load_hyperparams, train

        if args.steps is not None and args.steps < 1:
            raise ValueError(f"--steps must be a positive integer, got {args.steps}")
        if args.max_minutes is not None and not args.max_minutes > 0:
            raise ValueError(f"--max-minutes must be positive, got {args.max_minutes}")
        if args.n_envs is not None and args.n_envs < 1:
            raise ValueError(f"--n-envs must be a positive integer, got {args.n_envs}")
        algo = args.algo or load_hyperparams(None, args.hyperparams)["algo"]
        out = args.out or f"runs/{algo.replace('-', '_')}_seed{args.seed}"
        config = train(algo, steps=args.steps, seed=args.seed, out=out,
                       tensorboard=args.tensorboard, hyperparams=args.hyperparams,
                       pendulum=args.pendulum, scenario=args.scenario, n_envs=args.n_envs,
                       max_seconds=None if args.max_minutes is None else 60 * args.max_minutes,
                       progress_bar=not args.no_progress_bar)
    except (ImportError, ValueError) as exc:
        return fail("train-rl", exc)
    family = config["env"].get("scenario")
    print(f"{config['algo']} on pendulum '{config['env']['pendulum']['name']}'"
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
    add_imperfections_option(p)
    p.add_argument("--jobs", type=int, default=1, help="parallel workers (default 1)")
    p.add_argument("--json", metavar="FILE", help="write the summary as JSON")
    return p


def _run_eval_rl(args) -> int:
    try:
        from controllers.rl import evaluate, load_policy_controller
        from dip_env.bench import load_scenario

        if args.episodes < 1:
            raise ValueError(f"--episodes must be a positive integer, got {args.episodes}")
        controller = load_policy_controller(args.model)
        # The policy's own pendulum by default, so that a policy trained on another
        # pendulum runs on the shipped scenarios without naming it again.
        pendulum = args.pendulum or {"name": controller.pendulum_name,
                                     **controller.pendulum.to_dict()}
        scenario = on_pendulum(load_scenario(args.scenario), pendulum, args)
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
