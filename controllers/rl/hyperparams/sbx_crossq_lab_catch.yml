# sbx_crossq_lab with a quarter of the episodes started in the catch (docs/design/rl.md):
# links within 1 rad of upright at up to 5 rad/s, where the DIP's optimal swing-up is 0.4 s
# before its end. Nothing else changes. Half the episodes still start hanging.
#
#   dip-swingup train-rl --hyperparams sbx_crossq_lab_catch --n-envs 2 --seed 0 --max-minutes 100
#
# CrossQ on JAX (SBX, sbx.CrossQ) on DIPSwingUp-v0. CrossQ (Bhatt et al., ICLR 2024) is
# SAC with Batch Renormalization in the critics and no target networks: current and next
# state-actions go through the critic in one joint forward pass. One gradient step per env
# step, as SAC. See sac.yml for the ``env``, ``normalize`` and ``eval`` keys.
algo: sbx-crossq
env:
  pendulum: dip
  scenario: lab
  observation: encoders
  control_period: 0.02
  episode_seconds: 8.0
  reward: balance
  balance_weight: 1.0
  balance_angle_margin: 0.3
  balance_rate_margin: 2.0
  upright_start_prob: 0.25
  catch_start_prob: 0.25
  catch_start_angle: 1.0     # rad
  catch_start_rate: 5.0      # rad/s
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
