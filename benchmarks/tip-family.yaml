# A tuning family around tip-realistic (not a benchmark scenario): its imperfection levels
# drawn per trial from ranges around tip-realistic's, for tuning on seed 2000 without
# tuning to one point (benchmarks/tip_levers.py). velocity_noise is a pair (cart m/s,
# joint rad/s), not a range: 0.01 and 0.03, rate noise on the links above tip-realistic's.
name: tip-family
description: tip-realistic with its imperfection levels drawn from ranges per trial
pendulum: tip
param_spread: [0.03, 0.07]
cart_friction: [1.0, 2.0]
joint_friction: [0.003, 0.007]
position_noise: [[0.0005, 0.0015], [0.001, 0.003]]
velocity_noise: [0.01, 0.03]
delay: 0.005
control_period: 0.005
start_noise: 0.01
hold_seconds: 3.0
success_window: 2.0
# tip-realistic's swing-up time; 2.5 s until the robust balance gain made 3.0 s the better
# choice (the README's lever table was measured at 2.5 s).
tf: 3.0
winding: [1, 1, -1]
