# The triple pendulum (dip_env/pendulums/tip.yaml) as careful identification leaves a lab
# rig: the same kinds of imperfections as `realistic` for the DIP. The levels were fixed
# from what such a rig shows, before any controller was tuned on this scenario; the
# controller's choice (the swing-up time) is the last block.
name: tip-realistic
description: >-
  The triple pendulum as careful identification leaves a rig: every physical parameter
  within +-5% (jointly, independently), Coulomb friction on the cart (1.5 N) and the joints
  (0.005 N m), encoders with 1 mm / 2 mrad noise, rates with noise 0.02, 5 ms actuation
  delay.
pendulum: tip

# Model error. The rig's parameters come from the same kind of identification as the
# DIP's (Jahn et al. identified theirs from experiments on the rig), so the same +-5% on
# every mass, centre of mass, joint distance, inertia and damping, each drawn
# independently per trial.
param_spread: 0.05

# Friction the model does not have. A linear guide's Coulomb friction grows with the
# load on it: the DIP's 1 N is for a 0.8 kg cart carrying 1.36 kg of links (2.16 kg on
# the rails); this cart and its links weigh 3.35 kg, so 1 N x 3.35 / 2.16 = 1.55 N,
# rounded to 1.5 N. The joints run in the same kind of small ball bearings, whose
# friction torque at these loads is mostly seal and grease drag and hardly grows with
# the load: the DIP's 0.005 N m per joint. (The triple's identified viscous damping,
# 0.015 N m s/rad per joint, is in the nominal model already.)
cart_friction: 1.5
joint_friction: 0.005

# Sensors and actuator: the same encoders (1 mm on the cart, 2 mrad on each joint), the
# same rate noise (0.02 m/s and rad/s) and the same 5 ms actuation delay at a 5 ms
# control period as the DIP's rig.
position_noise: [0.001, 0.002]
velocity_noise: 0.02
delay: 0.005
control_period: 0.005
start_noise: 0.01

# The task: as `realistic`, balance held over the last 2 s of the 3 s after t_f.
hold_seconds: 3.0
success_window: 2.0

# The controller's choice, not the rig's: the swing-up time. The reference's end state is
# not pinned: the default, winding: robust (dip_swingup/winding_choice.py), chooses
# (1, 1, -1), link 3 coming up on the other side (th = -pi), where the cheapest extremal is
# (1, 1, 1). On 40 tuning trials (run seed 1000; benchmarks/results/tip_tracking*.json,
# python benchmarks/tip_tracking.py) tvlqr-adaptive succeeded with (1, 1, 1) in 17, 17 and
# 12 at 2.2, 2.5 and 3.0 s, with (1, -1, -1) in 21, 10 and 9, and with (1, 1, -1) in 36 at
# 2.5 s and 33 at 3.0 s (tvlqr: 13 and 23); the optimum of (1, -1, 1) leaves the track.
# Until the choice was the default, this file pinned (1, 1, -1) by hand. Once the balance
# gain was made robust to joint 3's friction (controllers.tracking.lqr.damping_robust_gain),
# 3.0 s did better than 2.5 s on 400 tuning trials: 94 and 98 of 100 against 88 and 94 here
# (run seeds 1000, 3000), 91 and 91 against 94 and 83 on benchmarks/tip-family.yaml (seeds
# 2000, 4000), with 3 trials leaving the track against 20; and 2.9 and 3.1 s gave 95 and 93
# (seed 1000), so 3.0 s is no lone good point (2.8 s: 43, 3.5 s: 77). README, "The triple
# pendulum".
tf: 3.0
