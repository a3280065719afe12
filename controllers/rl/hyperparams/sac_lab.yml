# Soft Actor-Critic with domain randomisation over the `lab` family of rigs, reading the
# encoders only; in the rl-baselines3-zoo manner (see sac.yml for the layout). Train with
#
#   dip-swingup train-rl --hyperparams sac_lab --seed 0 --max-minutes 85
#
# The SAC settings are sac.yml's, which learnt the nominal swing-up; what changes is the
# environment: every episode is a new rig, drawn as the benchmark draws a trial of `lab`
# (controllers/rl/training_env.py, RigFamilyTrainingEnv), and the policy sees what a rig
# without rate sensors gives it.
env:
  pendulum: dip
  # The family the rigs are drawn from: every imperfection of lab is on (parameter
  # spread, cart and joint friction, cart damping, encoder quantisation and noise, no
  # rate sensor, force noise, motor lag, 0-10 ms delay, a 5-15 N push). Episode k of
  # env seed s is trial k of benchmark run seed 10^6 + s, disjoint from the evaluation
  # (0) and tuning (1000) run seeds. train-rl --scenario overrides it.
  scenario: lab
  # [x, sin th, cos th] of the encoders, their backward differences over one decision,
  # and the previous action (which the delay and the motor lag have not yet applied):
  # the env's rate channel is never read (controllers/rl/observation.py).
  observation: encoders
  # The policy decides every 20 ms, as the nominal policy does; the physics runs at
  # lab's 5 ms control period (its delays are whole multiples of it) with the action
  # repeated 4 times, as PolicyController holds it in the benchmark.
  control_period: 0.02
  # Longer than the benchmark's 5.2 s, to teach holding beyond it.
  episode_seconds: 8.0
  # env reward + the balance bonus near upright at low rates, as in sac.yml.
  reward: balance
  balance_weight: 1.0
  balance_angle_margin: 0.3    # rad
  balance_rate_margin: 2.0     # rad/s
  # A quarter of the rigs start near upright (with the trial's push, noise and delay),
  # so that balancing a randomised rig is learnt early.
  upright_start_prob: 0.25
  # Not used with a scenario: the hanging start noise is the scenario's start_noise.
  reset_noise_scale: 0.01
n_timesteps: 500000          # an upper bound: the run is stopped by --max-minutes
n_envs: 1
policy: MlpPolicy
normalize:
  norm_obs: true
  norm_reward: false
  clip_obs: 10.0
learning_rate: 0.0003
buffer_size: 1000000         # every transition of an 85 min run (~90 steps/s)
learning_starts: 5000
batch_size: 256
tau: 0.005
gamma: 0.99                  # horizon ~100 decisions = 2 s
train_freq: 1
gradient_steps: 1
ent_coef: auto
policy_kwargs:
  net_arch: [256, 256]
eval:
  eval_freq: 10000           # env steps (decisions) between checks
  n_eval_episodes: 5         # EvalCallback, on rigs of env seed seed + 10000
  # The snapshot check runs tuning trials of lab (run seed 1000), never the evaluation
  # seeds (run seed 0): successes first, then the median final angle error.
  benchmark_scenario: lab
  benchmark_seed: 1000
  benchmark_trials: 20
