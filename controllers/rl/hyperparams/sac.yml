# Soft Actor-Critic on DIPSwingUp-v0, in the rl-baselines3-zoo manner.
#
# Keys under ``env`` configure the training environment (controllers/rl/training_env.py,
# ``make_training_env``); everything else goes to the SB3 constructor, except
# ``n_timesteps`` (default of --steps), ``n_envs``, ``normalize`` (VecNormalize
# kwargs or false) and ``eval`` (callback settings).
env:
  # 50 Hz decisions: the balance problem is easy at this rate and an episode has
  # 4x fewer decisions than at 0.005 s, so credit assignment is shorter. The
  # policy controller holds each action over 4 steps of the 5 ms benchmark.
  control_period: 0.02
  # 8 s episodes: the benchmark needs the links caught by ~3 s and held to 5.2 s;
  # a longer episode teaches holding beyond that.
  episode_seconds: 8.0
  # env reward + a bonus that is only earned near upright at low rates: a plain
  # height reward settles into spinning through the top (see the module docs).
  reward: balance
  balance_weight: 1.0
  balance_angle_margin: 0.3    # rad from upright where the bonus falls to 0.1
  balance_rate_margin: 2.0     # rad/s where the bonus falls to 0.1
  # A quarter of the episodes start near upright so that balancing is learnt
  # early and the value of arriving there slowly propagates into the swing-up.
  upright_start_prob: 0.25
  reset_noise_scale: 0.01
n_timesteps: 300000
n_envs: 1
policy: MlpPolicy
normalize:
  norm_obs: true
  norm_reward: false
  clip_obs: 10.0
learning_rate: 0.0003
buffer_size: 1000000       # keeps every transition of a 2 h run (~100 steps/s)
learning_starts: 5000      # random actions first: covers the swing-up region
batch_size: 256
tau: 0.005
gamma: 0.99                # horizon ~100 steps = 2 s at 0.02 s
train_freq: 1
gradient_steps: 1
ent_coef: auto
policy_kwargs:
  net_arch: [256, 256]
eval:
  eval_freq: 10000         # env steps between EvalCallback and benchmark evaluations
  n_eval_episodes: 5
