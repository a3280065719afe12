"""The controllers compared by the robustness benchmark, by name.

:data:`CONTROLLERS` says what each one is, what it reads and which extra it needs
(``dip-swingup controllers`` prints it); :func:`make_controller` builds one for a
scenario. Every controller starts from the scenario's nominal pendulum; only the
environment is perturbed. ``tvlqr-adaptive`` alone learns from what it measures
during the episode. References are solved once per process, swing-up time and
pendulum, and cached.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import lru_cache

from dip_env.model import PendulumParams
from dip_env.protocols import Controller, ReferenceTrajectory
from dip_env.robustness import nominal_scenario, scenario_params

__all__ = ["CONTROLLER_NAMES", "CONTROLLERS", "ControllerInfo", "make_controller",
           "reference_trajectory", "controller_reference"]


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
    ControllerInfo("tvlqr", "TVLQR on the optimal (indirect) swing-up, then LQR balance; "
                   "tuned weights, delay compensation", ("encoders", "rates")),
    ControllerInfo("tvlqr-initial", "tvlqr with the first, hand-picked weights",
                   ("encoders", "rates")),
    ControllerInfo("tvlqr-kf", "tvlqr reading only the encoders; rates from a Kalman filter on "
                   "the sampled linearisation", ("encoders",)),
    ControllerInfo("tvlqr-adaptive", "tvlqr for 0.5 s, then identification of the pendulum from "
                   "that swing and a re-planned optimal remainder, tracked by a new TVLQR",
                   ("encoders", "rates")),
    ControllerInfo("feedforward", "the optimal feedforward u*(t) alone, open loop", ()),
    ControllerInfo("tvlqr-inversion", "TVLQR on the inversion-based trajectory (the paper's "
                   "baseline)", ("encoders", "rates")),
    ControllerInfo("rl", "the committed Stable-Baselines3 SAC policy", ("encoders", "rates"),
                   extra="rl"),
)

CONTROLLER_NAMES = tuple(info.name for info in CONTROLLERS)


def reference_trajectory(kind: str, tf: float, params: PendulumParams | None = None,
                         winding=None):
    """The swing-up reference of one kind ("optimal" or "inversion") for a swing-up time (s).

    Solved once per process for each kind, t_f, pendulum (default: the paper's DIP) and
    winding of the end state (default: every link at +pi, the paper's).
    """
    params = params if params is not None else PendulumParams()
    winding = (1,) * params.n_links if winding is None else tuple(int(v) for v in winding)
    return _solved_reference(kind, float(tf), params, winding)


@lru_cache(maxsize=16)
def _solved_reference(kind: str, tf: float, params: PendulumParams, winding: tuple):
    if kind == "inversion":
        from controllers.inversion import solve_inversion

        return solve_inversion(tf, params, winding=winding)
    if kind == "optimal":
        from controllers.swingup import solve

        # The DIP's reference is the one every README figure was measured on: the cold
        # starts' extremal (the library's can be cheaper). Another pendulum refines the
        # extremals of its own library when one ships (controllers/extremals/), because
        # for the triple the cold starts miss the cheap extremals of some windings.
        library = _extremal_library(params) if params != PendulumParams() else False
        return solve(tf, params, winding=winding, library=library)
    raise ValueError(f"unknown reference kind {kind!r}; use 'optimal' or 'inversion'")


@lru_cache(maxsize=4)
def _extremal_library(params: PendulumParams):
    """The extremal library shipped for a pendulum (``controllers/extremals/*.npz``), or False."""
    from controllers.library import SHIPPED_PATH, ExtremalLibrary

    for path in sorted(SHIPPED_PATH.parent.glob("*.npz")):
        lib = ExtremalLibrary.load(path)
        if lib.applies_to(params):
            return lib
    return False


@lru_cache(maxsize=16)
def _tvlqr_design(kind: str, tf: float, dt: float, params: PendulumParams,
                  initial_weights: bool = False, winding=None):
    from controllers.tvlqr import INITIAL_EXCURSIONS, bryson_weights, design_tvlqr

    Q, R = (bryson_weights(**INITIAL_EXCURSIONS, n_links=params.n_links) if initial_weights
            else (None, None))
    return design_tvlqr(reference_trajectory(kind, tf, params, winding), dt=dt, Q=Q, R=R)


def _winding(scenario: dict):
    """The scenario's reference winding as a tuple, or None (the paper's)."""
    w = scenario.get("winding")
    return None if w is None else tuple(w)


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
    return reference_trajectory(kind, float(scenario["tf"]), scenario_params(scenario),
                                _winding(scenario))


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
        For an unknown name.
    ImportError
        For ``rl`` without the ``rl`` extra (the message says what to install).
    controllers._bvp.SolverDidNotConverge
        When no swing-up is found for the scenario's t_f.
    """
    if name not in CONTROLLER_NAMES:
        raise ValueError(f"unknown controller {name!r}; known: {', '.join(CONTROLLER_NAMES)}")
    # A family's ranges are drawn per trial; a controller is designed for their middle.
    scenario = nominal_scenario(scenario)
    dt = scenario["control_period"]
    delay_steps = int(round(scenario["delay"] / dt))
    params = scenario_params(scenario)
    if name == "rl":
        if params != PendulumParams():
            raise ValueError("the committed RL policy was trained on the 'dip' pendulum; "
                             f"scenario {scenario['name']!r} has another one "
                             f"({scenario['pendulum'].get('name')!r})")
        from controllers.rl import load_policy_controller

        return load_policy_controller()
    from controllers.tvlqr import TVLQRController

    kind = "inversion" if name == "tvlqr-inversion" else "optimal"
    tf = float(scenario["tf"])
    winding = _winding(scenario)
    trajectory = reference_trajectory(kind, tf, params, winding)
    design = _tvlqr_design(kind, tf, float(dt), params, name == "tvlqr-initial", winding)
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
