"""The controllers compared by the robustness benchmark, by name.

:data:`CONTROLLERS` says what each one is, what it reads and which extra it needs
(``dip-swingup controllers`` prints it); :func:`make_controller` builds one for a
scenario. Every controller starts from the scenario's nominal pendulum; only the
environment is perturbed. ``tvlqr-adaptive`` alone learns from what it measures
during the episode. References are solved once per process, swing-up time and
pendulum, and cached.
"""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass
from functools import lru_cache

import numpy as np

from dip_env.model import ChainDynamics, PendulumParams
from dip_env.protocols import Controller, ReferenceTrajectory
from dip_env.robustness import nominal_scenario, scenario_params

__all__ = ["CONTROLLER_NAMES", "CONTROLLERS", "ControllerInfo", "ControllerUnavailable",
           "make_controller", "reference_trajectory", "controller_reference"]


class ControllerUnavailable(RuntimeError):
    """A controller that cannot be built for a scenario; the message says why (no swing-up
    found at the scenario's t_f, a policy trained for another pendulum, a missing extra)."""


@dataclass(frozen=True)
class ControllerInfo:
    """What a controller of the catalog is and what it needs.

    Attributes
    ----------
    name : str
        Its name in the benchmark and on the command line.
    summary : str
        One line on what it is.
    reads : tuple of str
        The measurements it uses: "encoders" (cart and joint positions), "rates"
        (the measured cart and joint rates), or none (open loop).
    extra : str or None
        The optional install extra it needs (``pip install ".[rl]"``), or None.
    """

    name: str
    summary: str
    reads: tuple[str, ...]
    extra: str | None = None

    def to_dict(self) -> dict:
        """JSON-ready form (lists for tuples)."""
        return {**asdict(self), "reads": list(self.reads)}


#: The benchmark's controllers, in the order the README's tables list them.
CONTROLLERS = (
    ControllerInfo("tvlqr", "TVLQR on the optimal (indirect) swing-up, then LQR balance (for "
                   "the triple, a gain robust to joint 3's friction); tuned weights, delay "
                   "compensation", ("encoders", "rates")),
    ControllerInfo("tvlqr-initial", "tvlqr with the first, hand-picked weights",
                   ("encoders", "rates")),
    ControllerInfo("tvlqr-kf", "tvlqr reading only the encoders; rates from a Kalman filter on "
                   "the sampled linearisation", ("encoders",)),
    ControllerInfo("tvlqr-adaptive", "tvlqr for 0.5 s, then identification of the pendulum from "
                   "that swing and a re-planned optimal remainder, tracked by a new TVLQR",
                   ("encoders", "rates")),
    ControllerInfo("tvlqr-rig", "tvlqr-adaptive for a rig: encoders only; a Kalman filter with a "
                   "cart disturbance observer, identification from smoothed encoder records with "
                   "any push fitted out, re-planned twice (the DIP), the motor lag in the model, a "
                   "balance dithered against joint friction that switches to the actuator delay "
                   "identified after the catch (the DIP)",
                   ("encoders",)),
    ControllerInfo("feedforward", "the optimal feedforward u*(t) alone, open loop", ()),
    ControllerInfo("tvlqr-inversion", "TVLQR on the inversion-based trajectory (the paper's "
                   "baseline)", ("encoders", "rates")),
    ControllerInfo("rl", "the committed Stable-Baselines3 SAC policy", ("encoders", "rates"),
                   extra="rl"),
    ControllerInfo("rl-lab", "SAC policy trained with domain randomisation on lab, "
                   "encoder-only", ("encoders",), extra="rl"),
)

#: The catalog's trained policies: name -> policy directory name in controllers/rl/policies.
_POLICIES = {"rl": "sac_dip", "rl-lab": "sac_dip_lab"}

CONTROLLER_NAMES = tuple(info.name for info in CONTROLLERS)


def reference_trajectory(kind: str, tf: float, params: PendulumParams | None = None,
                         winding="paper"):
    """The swing-up reference of one kind ("optimal" or "inversion") for a swing-up time (s).

    Parameters
    ----------
    kind : {"optimal", "inversion"}
    tf : float
        Swing-up time (s).
    params : PendulumParams, optional
        The pendulum (default: the paper's DIP).
    winding : "paper", "best" or sequence of odd int
        The end state (:mod:`controllers.optimal.winding`). ``"paper"``: what the paper's
        method finds, every link ending at pi, solved from the cold starts
        (the inversion-based guess and the shape guesses) without the shipped
        library of extremals. ``"best"``: the cheapest swing-up over the
        windings, library included. A pinned winding, e.g. ``(1, -1)`` or
        ``(1, 1)``: the cheapest of that winding, library included. The
        inversion-based reference (the paper's baseline) ends at every link at
        pi unless a winding is pinned.

    Solved once per process for each kind, t_f, pendulum and winding.

    Warns
    -----
    UserWarning
        When the reference's cart leaves the track: the minimum-effort problem has
        no track constraint, and tracking such a reference ends every episode early.
    """
    params = params if params is not None else PendulumParams()
    winding = winding if isinstance(winding, str) else tuple(winding)
    reference = _solved_reference(kind, float(tf), params, winding)
    cart = np.asarray(reference.x)[:, 0]
    farthest = float(cart[np.argmax(np.abs(cart))])
    if abs(farthest) > params.track_half_length:
        warnings.warn(
            f"the {kind} swing-up of t_f = {float(tf):g} s (winding {winding}) moves the cart "
            f"to {farthest:+.3f} m, off the track of +-{params.track_half_length:g} m: "
            f"tracking it leaves the track; choose another t_f or winding "
            f"(`dip-swingup solve --tf T --winding W` reports the cart range)", stacklevel=2)
    return reference


@lru_cache(maxsize=16)
def _solved_reference(kind: str, tf: float, params: PendulumParams, winding):
    if kind == "inversion":
        from controllers.optimal.inversion import solve_inversion

        return solve_inversion(tf, params,
                               winding=None if winding in ("best", "paper") else winding)
    if kind == "optimal":
        from controllers.optimal.swingup import solve

        if winding == "paper":
            return solve(tf, params, winding=(1,) * params.n_links, library=False)
        return solve(tf, params, winding=winding)
    raise ValueError(f"unknown reference kind {kind!r}; use 'optimal' or 'inversion'")


@lru_cache(maxsize=16)
def _tvlqr_design(kind: str, tf: float, dt: float, params: PendulumParams, winding,
                  initial_weights: bool = False):
    from controllers.tracking.tvlqr import (INITIAL_EXCURSIONS, bryson_weights, design_tvlqr,
                                   with_balance_gain)

    Q, R = (bryson_weights(**INITIAL_EXCURSIONS, n_links=params.n_links) if initial_weights
            else (None, None))
    design = design_tvlqr(reference_trajectory(kind, tf, params, winding), dt=dt, Q=Q, R=R)
    gain = friction_robust_balance_gain(design, params)
    return design if gain is None else with_balance_gain(design, gain)


def friction_robust_balance_gain(design, params: PendulumParams):
    """The balance gain robust to friction in one joint, for the pendulum's N; or None.

    :func:`controllers.tracking.lqr.damping_robust_gain` from the design's balance LQR, for the
    joint :data:`controllers.tracking.tvlqr.FRICTION_ROBUST_JOINT_BY_LINKS` names for N; None
    for an N without one (the DIP).

    Parameters
    ----------
    design : controllers.tracking.tvlqr.TVLQRResult
        Designed for ``params``.
    params : PendulumParams

    Returns
    -------
    ndarray, shape (2(N+1),), or None
    """
    from controllers.tracking.lqr import damping_robust_gain
    from controllers.tracking.tvlqr import FRICTION_ROBUST_JOINT_BY_LINKS

    joint = FRICTION_ROBUST_JOINT_BY_LINKS.get(params.n_links)
    if joint is None:
        return None
    return damping_robust_gain(ChainDynamics(params), design.balance.K, design.dt, joint=joint).K


def controller_reference(name: str, scenario: dict) -> ReferenceTrajectory | None:
    """The swing-up reference a controller of the catalog tracks, or None (``rl``, ``rl-lab``).

    Parameters
    ----------
    name : str
        One of :data:`CONTROLLER_NAMES`.
    scenario : dict
        A validated scenario (its ``tf`` is the swing-up time).
    """
    if name not in CONTROLLER_NAMES:
        raise ValueError(f"unknown controller {name!r}; known: {', '.join(CONTROLLER_NAMES)}")
    if name in _POLICIES:
        return None
    kind = "inversion" if name == "tvlqr-inversion" else "optimal"
    return reference_trajectory(kind, float(scenario["tf"]), scenario_params(scenario),
                                _winding(scenario))


def _winding(scenario: dict):
    winding = scenario["winding"]
    return winding if isinstance(winding, str) else tuple(winding)


def make_controller(name: str, scenario: dict) -> Controller:
    """A fresh controller for a validated scenario (its t_f, control period and delay).

    Parameters
    ----------
    name : str
        One of :data:`CONTROLLER_NAMES`.
    scenario : dict
        From :func:`dip_env.robustness.load_scenario`; for a family (ranges), the
        controller is designed for :func:`dip_env.robustness.nominal_scenario`.

    Returns
    -------
    dip_env.protocols.Controller

    Raises
    ------
    ValueError
        For an unknown name, or ``rl``/``rl-lab`` on a scenario whose pendulum is
        not the committed policy's (``dip``).
    ImportError
        For ``rl``/``rl-lab`` without the ``rl`` extra (the message says what to
        install).
    controllers.optimal._bvp.SolverDidNotConverge
        When no swing-up is found for the scenario's t_f.
    """
    if name not in CONTROLLER_NAMES:
        raise ValueError(f"unknown controller {name!r}; known: {', '.join(CONTROLLER_NAMES)}")
    # A family's ranges are drawn per trial; a controller is designed for their middle.
    scenario = nominal_scenario(scenario)
    dt = scenario["control_period"]
    delay_steps = int(round(scenario["delay"] / dt))
    params = scenario_params(scenario)
    if name in _POLICIES:
        from controllers.rl import DEFAULT_POLICY_DIR, load_policy_controller

        controller = load_policy_controller(DEFAULT_POLICY_DIR.parent / _POLICIES[name])
        controller.check_scenario(scenario)
        return controller
    from controllers.tracking.tvlqr import FRICTION_ROBUST_JOINT_BY_LINKS, TVLQRController

    kind = "inversion" if name == "tvlqr-inversion" else "optimal"
    tf = float(scenario["tf"])
    trajectory = reference_trajectory(kind, tf, params, _winding(scenario))
    design = _tvlqr_design(kind, tf, float(dt), params, _winding(scenario),
                           name == "tvlqr-initial")
    if name == "feedforward":
        return TVLQRController(trajectory, design=design, feedback=False)
    if name == "tvlqr-adaptive":
        from controllers.tracking.adaptive import ReplanningTVLQRController

        # The design's balance gain is already the friction-robust one where N has one
        # (_tvlqr_design); the re-planned designs keep it.
        robust = params.n_links in FRICTION_ROBUST_JOINT_BY_LINKS
        return ReplanningTVLQRController(trajectory, design, delay_steps=delay_steps,
                                         balance_gain=design.balance.K if robust else None)
    if name == "tvlqr-rig":
        from controllers.tracking.rig import RigController, rig_balance_settings, rig_identify_at

        n = params.n_links
        pos, quant = scenario["position_noise"], scenario["quantization"]
        return RigController(trajectory, design, delay_steps=delay_steps,
                             identify_at=rig_identify_at(n, tf, float(dt)),
                             force_lag=scenario["force_lag"], position_std=[pos[0]] + [pos[1]] * n,
                             quantization=[quant[0]] + [quant[1]] * n,
                             **rig_balance_settings(n))
    controller = TVLQRController(trajectory, design=design, delay_steps=delay_steps)
    if name == "tvlqr-kf":
        from controllers.estimation.kalman import PositionKalmanEstimator

        pos_std = [scenario["position_noise"][0]] + [scenario["position_noise"][1]] * trajectory.params.n_links
        quant = [scenario["quantization"][0]] + [scenario["quantization"][1]] * trajectory.params.n_links
        # A floor keeps the filter well posed on a noise-free scenario.
        pos_std = [max(s, 1e-4) for s in pos_std]
        controller.estimator = PositionKalmanEstimator(controller.design, position_std=pos_std,
                                                       quantization=quant)
        controller.reset()
    return controller
