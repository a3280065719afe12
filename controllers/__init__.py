"""Swing-up controllers of the cart-pendulum, one subpackage per kind of method.

* :mod:`controllers.optimal`: the minimum-effort swing-up (inversion-based guess, indirect and
  direct solvers, windings, the extremal library, re-planning, trajectories);
* :mod:`controllers.estimation`: Kalman filtering and identification from encoder readings;
* :mod:`controllers.tracking`: balance LQR, time-varying LQR tracking, the adaptive re-planning
  TVLQR and the encoder-only rig controller;
* :mod:`controllers.rl`: the Stable-Baselines3 baseline (optional ``rl`` extra);
* :mod:`controllers.errors`: the public exceptions.

The package builds on :mod:`dip_env.model` only; the benchmark's catalog of controllers by
name and the command line sit above it, in :mod:`dip_swingup`.
"""
