# The triple pendulum (dip_env/pendulums/tip.yaml) without imperfections: the controller's
# own model, no friction, noise, delay or model error; the start state has the
# environment's default noise (uniform, 0.01). The swing-up time is tip-realistic's, and
# the reference's winding is pinned to the one the default (robust) chooses there, so that
# both track the same reference (see there why).
name: tip-nominal
description: >-
  The triple pendulum with the controller's own model: no friction, measurement noise,
  delay or model error; tip-realistic's swing-up time (3.0 s) and end state (1, 1, -1).
pendulum: tip
tf: 3.0
winding: [1, 1, -1]
hold_seconds: 3.0
success_window: 2.0
control_period: 0.005
start_noise: 0.01
