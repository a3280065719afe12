# lab with a 3 s swing-up (benchmarks/: the check pendulums of docs/design/derived_settings.md).
# lab: what lab rigs show, every imperfection at once, read through encoders only.
# A family: each range [lo, hi] is drawn uniformly per trial (seeded), so the benchmark
# meets a different rig every trial; controllers are designed for the middle of each range.
name: lab-tf3
description: >-
  A family of lab rigs: parameters identified to 2-8%, cart and joint Coulomb friction,
  cart viscous friction, encoders of 2048-8192 counts per turn with noise, no rate sensor
  (rates are differenced encoder readings), force noise, motor lag, 0-10 ms delay and a
  push during the swing, all at once.
tf: 3.0
hold_seconds: 3.0
success_window: 2.0
control_period: 0.005
start_noise: 0.01
# Identified models: masses and lengths to a few %, inertias and dampings less well.
param_spread: [0.02, 0.08]
# Belt- or rack-driven carts on linear bearings: 0.5-2 N of stiction-like Coulomb friction
# and some viscous drag; joints on ball bearings with an encoder on the shaft.
cart_friction: [0.5, 2.0]              # N
extra_cart_damping: [0.0, 1.0]         # N s/m
joint_friction: [0.002, 0.008]         # N m
# Cart encoder 0.1-0.5 mm; angle encoders 8192 to 2048 counts per turn (0.77-3.1 mrad);
# electrical noise up to 1 mm / 1 mrad. No tachometers: the driver differences positions.
quantization: [[0.0001, 0.0005], [0.00077, 0.0031]]   # m, rad
position_noise: [[0.0, 0.001], [0.0, 0.001]]         # m, rad
rate_measurement: difference
# Motor driver: 0.5-1.5 N of force ripple, a 2-8 ms current/torque lag, and 0-2 control
# periods of computation and bus delay.
action_noise: [0.5, 1.5]               # N
force_lag: [0.002, 0.008]              # s
delay: [0.0, 0.01]                     # s, a whole number of 5 ms periods
# Somebody bumps the rig, or a cable snags: a 50 ms push during the swing.
pulse_force: [5.0, 15.0]               # N
pulse_duration: 0.05                   # s
pulse_window: [0.2, 2.0]               # s
