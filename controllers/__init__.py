"""Swing-up controllers of the cart-pendulum, each in its own module.

* :mod:`controllers.inversion`: Graichen's inversion-based feedforward (the initial guess);
* :mod:`controllers.indirect`, :mod:`controllers.swingup`: the Pontryagin (indirect) minimum-effort
  swing-up and the pipeline that finds the best extremal;
* :mod:`controllers.direct`: the direct Hermite-Simpson transcription used as the cross-check;
* :mod:`controllers.trajectory`: the trajectory result and its file format;
* :mod:`controllers.lqr`, :mod:`controllers.tvlqr`, :mod:`controllers.estimator`: balance LQR,
  time-varying LQR tracking and the position-only Kalman filter;
* :mod:`controllers.identification`, :mod:`controllers.replan`, :mod:`controllers.adaptive`:
  identification of the lumped parameters, re-planning, and the adaptive TVLQR;
* :mod:`controllers.rl`: the Stable-Baselines3 baseline (optional ``rl`` extra).

The package builds on :mod:`dip_env.model` only; the benchmark's catalog of controllers by
name and the command line sit above it, in :mod:`dip_swingup`.
"""
