# sbx_crossq_lab.yml with the balance bonus narrowed to what the benchmark counts as
# balanced: within ANGLE_TOLERANCE = 0.1 rad of upright with every rate below
# RATE_TOLERANCE = 1 rad/s (dip_env.bench.rollout) over the success window. With
# sbx_crossq_lab's margins (0.3 rad, 2 rad/s) a state at those tolerances still earns 43% of
# the bonus; here it earns 1%, so the bonus pays for the balance the benchmark scores and
# not for a loose one. Everything else is sbx_crossq_lab's.
#
#   dip-swingup train-rl --hyperparams sbx_crossq_lab_tight --n-envs 2 --seed 0 --max-minutes 100
#
# Why: of the committed rl-lab's (sbx_crossq_lab, seed 2) failures on 300 lab trials, half
# ended upright but were not held over the whole window (benchmarks/rl_lab_ablation.py,
# docs/design/rl.md).
algo: sbx-crossq
env:
  pendulum: dip
  scenario: lab
  observation: encoders
  control_period: 0.02
  episode_seconds: 8.0
  reward: balance
  balance_weight: 1.0
  balance_angle_margin: 0.1     # rad: ANGLE_TOLERANCE
  balance_rate_margin: 1.0      # rad/s: RATE_TOLERANCE
  upright_start_prob: 0.25
  reset_noise_scale: 0.01
n_timesteps: 2000000        # an upper bound: the run is stopped by --max-minutes
n_envs: 1                    # train-rl --n-envs N: N copies, N x gradient_steps
vec_env: dummy               # or subproc (see docs/design/rl.md, trainer speed)
policy: MlpPolicy
normalize:
  norm_obs: true
  norm_reward: false
  clip_obs: 10.0
learning_rate: 0.001       # the paper's and the zoo's MuJoCo setting (crossq.yml)
buffer_size: 1000000
learning_starts: 5000
batch_size: 256
gamma: 0.99
train_freq: 1
gradient_steps: 1
policy_delay: 3            # actor and entropy updated every 3rd critic step (paper, zoo)
ent_coef: auto
# No tau: CrossQ has no target network. SBX's defaults, the paper's: Adam beta1 0.5,
# BatchRenorm momentum 0.99, renorm warm-up 100k steps, 2 critics.
policy_kwargs:
  net_arch:
    pi: [256, 256]
    # The paper widens the critic to 2048 (SBX's default 1024) for faster learning per
    # sample; on this CPU a 1024-wide critic costs about 5x the time of a 256-wide one per
    # step (docs/design/rl.md), so this keeps SAC's width, with which CrossQ already works
    # (SBX's note in sbx/crossq/policies.py).
    qf: [256, 256]
eval:
  eval_freq: 10000
  n_eval_episodes: 5
  benchmark_scenario: lab
  benchmark_seed: 1000
  benchmark_trials: 20
