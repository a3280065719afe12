"""The controllers compared by the robustness benchmark, by name.

=====================  ============================================================
name                   what it is
=====================  ============================================================
tvlqr                  TVLQR on the optimal (indirect) trajectory, full state, tuned weights
tvlqr-initial          the same with the first, hand-picked weights
tvlqr-kf               the same, reading only the encoders; rates from a Kalman filter
tvlqr-adaptive         tvlqr for 0.5 s, then identification of the model from that swing and
                       a re-planned optimal remainder for it, tracked by a new TVLQR
feedforward            the optimal feedforward u*(t) alone, open loop
tvlqr-inversion        TVLQR on the inversion-based trajectory (the paper's baseline)
rl                     the committed Stable-Baselines3 policy (needs the ``rl`` extra)
=====================  ============================================================

Every controller starts from the nominal model; only the environment is perturbed.
``tvlqr-adaptive`` alone learns from what it measures during the episode.
References are solved once per process and swing-up time, and cached.
"""

from __future__ import annotations

from functools import lru_cache

from dip_env.model import PendulumParams
from dip_env.protocols import Controller, ReferenceTrajectory

__all__ = ["CONTROLLER_NAMES", "make_controller", "reference_trajectory", "controller_reference"]

CONTROLLER_NAMES = ("tvlqr", "tvlqr-initial", "tvlqr-kf", "tvlqr-adaptive", "feedforward",
                    "tvlqr-inversion", "rl")


@lru_cache(maxsize=16)
def reference_trajectory(kind: str, tf: float, params: PendulumParams | None = None):
    """The swing-up reference of one kind ("optimal" or "inversion") for a swing-up time (s)."""
    params = params if params is not None else PendulumParams()
    if kind == "inversion":
        from controllers.inversion import solve_inversion

        return solve_inversion(tf, params)
    if kind == "optimal":
        from controllers.swingup import solve

        return solve(tf, params)
    raise ValueError(f"unknown reference kind {kind!r}; use 'optimal' or 'inversion'")


@lru_cache(maxsize=16)
def _tvlqr_design(kind: str, tf: float, dt: float, initial_weights: bool = False):
    from controllers.tvlqr import INITIAL_EXCURSIONS, bryson_weights, design_tvlqr

    Q, R = bryson_weights(**INITIAL_EXCURSIONS) if initial_weights else (None, None)
    return design_tvlqr(reference_trajectory(kind, tf), dt=dt, Q=Q, R=R)


def controller_reference(name: str, scenario: dict) -> ReferenceTrajectory | None:
    """The swing-up reference a controller of the catalog tracks, or None (``rl``).

    Parameters
    ----------
    name : str
        One of :data:`CONTROLLER_NAMES`.
    scenario : dict
        A validated scenario (its ``tf`` is the swing-up time).
    """
    if name not in CONTROLLER_NAMES:
        raise ValueError(f"unknown controller {name!r}; known: {', '.join(CONTROLLER_NAMES)}")
    if name == "rl":
        return None
    kind = "inversion" if name == "tvlqr-inversion" else "optimal"
    return reference_trajectory(kind, float(scenario["tf"]))


def make_controller(name: str, scenario: dict) -> Controller:
    """A fresh controller for a validated scenario (its t_f, control period and delay).

    Parameters
    ----------
    name : str
        One of :data:`CONTROLLER_NAMES`.
    scenario : dict
        From :func:`dip_env.robustness.load_scenario`.

    Returns
    -------
    dip_env.protocols.Controller

    Raises
    ------
    ValueError
        For an unknown name.
    ImportError
        For ``rl`` without the ``rl`` extra (the message says what to install).
    controllers._bvp.SolverDidNotConverge
        When no swing-up is found for the scenario's t_f.
    """
    if name not in CONTROLLER_NAMES:
        raise ValueError(f"unknown controller {name!r}; known: {', '.join(CONTROLLER_NAMES)}")
    dt = scenario["control_period"]
    delay_steps = int(round(scenario["delay"] / dt))
    if name == "rl":
        from controllers.rl import load_policy_controller

        return load_policy_controller()
    from controllers.tvlqr import TVLQRController

    kind = "inversion" if name == "tvlqr-inversion" else "optimal"
    tf = float(scenario["tf"])
    trajectory = reference_trajectory(kind, tf)
    design = _tvlqr_design(kind, tf, float(dt), name == "tvlqr-initial")
    if name == "feedforward":
        return TVLQRController(trajectory, design=design, feedback=False)
    if name == "tvlqr-adaptive":
        from controllers.adaptive import ReplanningTVLQRController

        return ReplanningTVLQRController(trajectory, design, delay_steps=delay_steps)
    controller = TVLQRController(trajectory, design=design, delay_steps=delay_steps)
    if name == "tvlqr-kf":
        from controllers.estimator import PositionKalmanEstimator

        pos_std = [scenario["position_noise"][0]] + [scenario["position_noise"][1]] * trajectory.params.n_links
        quant = [scenario["quantization"][0]] + [scenario["quantization"][1]] * trajectory.params.n_links
        # A floor keeps the filter well posed on a noise-free scenario.
        pos_std = [max(s, 1e-4) for s in pos_std]
        controller.estimator = PositionKalmanEstimator(controller.design, position_std=pos_std,
                                                       quantization=quant)
        controller.reset()
    return controller
