# harsh: beyond the lab family in every direction at once, read through encoders only.
# Each range [lo, hi] is drawn uniformly per trial (seeded).
name: harsh
description: >-
  Beyond lab rigs in every direction at once: parameters off by 8-12%, 2-3 N of cart
  friction, sticky joints, coarse and noisy encoders without rate sensors, a slow motor,
  5-15 ms of delay and a 15-25 N push during the swing.
tf: 2.2
hold_seconds: 3.0
success_window: 2.0
control_period: 0.005
start_noise: 0.01
# A poorly identified pendulum (or one whose links were changed since).
param_spread: [0.08, 0.12]
# A worn cart bearing and sticky joint bearings.
cart_friction: [2.0, 3.0]              # N
extra_cart_damping: [0.5, 1.5]         # N s/m
joint_friction: [0.006, 0.012]         # N m
# Coarse encoders (0.5-2 mm on the cart, 2048-1024 counts per turn) with noise up to
# 2 mm / 3 mrad; rates differenced from them.
quantization: [[0.0005, 0.002], [0.0031, 0.0061]]    # m, rad
position_noise: [[0.001, 0.002], [0.002, 0.003]]     # m, rad
rate_measurement: difference
# A weak drive: 1.5-3 N of force noise, an 8-15 ms lag, 5-15 ms of delay.
action_noise: [1.5, 3.0]               # N
force_lag: [0.008, 0.015]              # s
delay: [0.005, 0.015]                  # s, a whole number of 5 ms periods
# A hard knock during the swing.
pulse_force: [15.0, 25.0]              # N
pulse_duration: 0.05                   # s
pulse_window: [0.2, 2.0]               # s
