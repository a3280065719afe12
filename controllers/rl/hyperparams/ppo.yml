# Proximal Policy Optimisation on DIPSwingUp-v0, in the rl-baselines3-zoo manner.
# On-policy: cheap per step (about 1,600 env steps/s on 8 DummyVecEnv copies
# here) but needs many more steps than SAC. See sac.yml for the ``env``,
# ``normalize`` and ``eval`` keys.
env:
  control_period: 0.02
  episode_seconds: 8.0
  reward: balance
  balance_weight: 1.0
  balance_angle_margin: 0.3
  balance_rate_margin: 2.0
  upright_start_prob: 0.25
  reset_noise_scale: 0.01
n_timesteps: 5000000
n_envs: 8                  # DummyVecEnv: SubprocVecEnv was 3x slower on 2 cores
policy: MlpPolicy
normalize:                 # VecNormalize clearly helps PPO (zoo default for MuJoCo)
  norm_obs: true
  norm_reward: true
  clip_obs: 10.0
n_steps: 512               # x 8 envs = 4096 transitions per update
batch_size: 256
n_epochs: 10
gamma: 0.99
gae_lambda: 0.95
clip_range: 0.2
ent_coef: 0.0
learning_rate: 0.0003
max_grad_norm: 0.5
vf_coef: 0.5
policy_kwargs:
  net_arch:
    pi: [256, 256]
    vf: [256, 256]
  log_std_init: -0.5
eval:
  eval_freq: 50000         # env steps (all copies together)
  n_eval_episodes: 5
