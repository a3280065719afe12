"""Swing-up controllers of the cart-pendulum, each in its own module.

* :mod:`controllers.inversion`: Graichen's inversion-based feedforward (the initial guess);
* :mod:`controllers.indirect`, :mod:`controllers.swingup`: the Pontryagin (indirect) minimum-effort
  swing-up and the pipeline that finds the best extremal;
* :mod:`controllers.direct`: the direct Hermite-Simpson transcription used as the cross-check;
* :mod:`controllers.trajectory`: the trajectory result and its file format;
* :mod:`controllers.lqr`, :mod:`controllers.tvlqr`, :mod:`controllers.estimator`: balance LQR,
  time-varying LQR tracking and the position-only Kalman filter;
* :mod:`controllers.rl`: the Stable-Baselines3 baseline (optional ``rl`` extra);
* :mod:`controllers.catalog`: the controllers of the robustness benchmark by name.
"""
