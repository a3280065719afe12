"""The controllers compared by the robustness benchmark, by name.

A registry in the way of dm_control's ``@SUITE.add``: every controller of the catalog is a
factory function ``factory(scenario) -> Controller`` decorated with :func:`register`, which
records what it is, what it reads and which extra it needs (:data:`CONTROLLERS`;
``dip-swingup controllers`` prints them). :func:`make_controller` builds one for a scenario.
Every controller starts from the scenario's nominal pendulum; only the environment is
perturbed. ``tvlqr-adaptive`` alone learns from what it measures during the episode. The
tuned numbers each factory uses are loaded for the scenario's pendulum
(:mod:`controllers.tuning`). References are solved once per process, swing-up time and
pendulum, and cached; callers get a copy.

A user's own controller joins the benchmark by name, without editing this module:

* ``module:attribute`` (e.g. ``--controllers my_pkg.my_module:MyController``): the attribute
  is a class following :class:`dip_env.protocols.Controller` whose constructor takes the
  validated (nominal) scenario dict, or a factory function taking it;
* an entry point of the group :data:`ENTRY_POINT_GROUP` in an installed package's metadata,
  whose name is the controller's name and whose value is such a ``module:attribute``::

      [project.entry-points."dip_swingup.controllers"]
      my-controller = "my_pkg.my_module:MyController"

The catalog's own names come first; an entry point of the same name is not used.
"""

from __future__ import annotations

import copy
import importlib
import importlib.metadata
import inspect
import json
import time
import warnings
from contextlib import contextmanager
from dataclasses import asdict, dataclass, replace
from functools import lru_cache
from typing import Callable

import numpy as np

from controllers.errors import SolverDidNotConverge
from dip_env.model import PendulumParams
from dip_env.protocols import Controller, ReferenceTrajectory
from dip_env.bench import nominal_scenario, scenario_params

__all__ = ["CONTROLLER_NAMES", "CONTROLLERS", "ControllerInfo", "ControllerUnavailable",
           "ENTRY_POINT_GROUP", "register", "controller_info", "controller_names",
           "entry_point_controllers",
           "make_controller", "reference_trajectory", "controller_reference",
           "resolve_winding", "scenario_winding", "winding_choice"]

#: The entry point group through which installed packages add controllers.
ENTRY_POINT_GROUP = "dip_swingup.controllers"


class ControllerUnavailable(ValueError):
    """A controller that cannot be built for a scenario; the one-line message says why (no
    swing-up found at the scenario's t_f, a policy trained for another pendulum, a missing
    extra). A ValueError: the scenario is not one the controller can be built for."""


@dataclass(frozen=True)
class ControllerInfo:
    """What a controller is and what it needs.

    Attributes
    ----------
    name : str
        Its name in the benchmark and on the command line.
    summary : str
        One line on what it is (for a user's controller: its docstring's first line).
    reads : tuple of str or None
        The measurements it uses: "encoders" (cart and joint positions), "rates"
        (the measured cart and joint rates), or none (open loop); None where not
        declared (a user's controller).
    extra : str or None
        The optional install extra it needs (``pip install ".[rl]"``), or None.
    source : str
        ``"catalog"``, ``"entry point"`` or ``"module:attribute"``.
    """

    name: str
    summary: str
    reads: tuple[str, ...] | None
    extra: str | None = None
    source: str = "catalog"

    def to_dict(self) -> dict:
        """JSON-ready form (lists for tuples)."""
        return {**asdict(self), "reads": None if self.reads is None else list(self.reads)}


@dataclass(frozen=True)
class _Entry:
    """A resolved controller name: what it is, how to build it, the reference it tracks."""

    info: ControllerInfo
    factory: Callable[[dict], Controller]
    reference: str | None


_CATALOG: dict[str, _Entry] = {}


def register(name: str, *, summary: str, reads=(), extra: str | None = None,
             reference: str | None = "optimal"):
    """Decorator: add ``factory(scenario) -> Controller`` to the catalog under ``name``.

    Parameters
    ----------
    name : str
        The controller's name; registering a name twice is refused.
    summary : str
        One line on what it is.
    reads : sequence of str
        What it measures (see :class:`ControllerInfo`).
    extra : str, optional
        The install extra it needs.
    reference : {"optimal", "inversion"} or None
        The kind of swing-up reference it tracks (:func:`controller_reference`), or None.

    Returns
    -------
    callable
        The decorator; it returns the factory unchanged.
    """
    if name in _CATALOG:
        raise ValueError(f"controller {name!r} is already registered")
    if reference not in ("optimal", "inversion", None):
        raise ValueError(f"reference must be 'optimal', 'inversion' or None, got {reference!r}")

    def decorate(factory):
        _CATALOG[name] = _Entry(ControllerInfo(name, summary, tuple(reads), extra), factory,
                                reference)
        return factory

    return decorate


# --- references and designs, cached ------------------------------------------------------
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

    Returns
    -------
    controllers.optimal.trajectory.Trajectory
        A copy of the reference solved once per process for each kind, t_f, pendulum and
        winding: changing it leaves the cached one as it was. An optimal extremal whose
        cart passes the re-plans' bound (:data:`controllers.optimal.replan.
        DEFAULT_CART_FRACTION` of the track) is replaced by the cheapest swing-up of its
        winding that keeps within it (:func:`controllers.optimal.direct.held_on_track`;
        ``extra["held_on_track"]`` has the extremal's J and reach): the minimum-effort
        problem has no track, and a reference that passes the end of the track by
        millimetres leaves its tracking no room. With ``"best"`` that is the cheapest held
        swing-up over the windings.

    Warns
    -----
    UserWarning
        When the reference's cart leaves the track, or passes the bound and no swing-up
        within it was found: tracking such a reference ends episodes early.
    """
    params = params if params is not None else PendulumParams()
    winding = winding if isinstance(winding, str) else tuple(winding)
    reference = copy.deepcopy(_solved_reference(kind, float(tf), params, winding))
    cart = np.asarray(reference.x)[:, 0]
    farthest = float(cart[np.argmax(np.abs(cart))])
    if "not_held" in reference.extra:
        warnings.warn(
            f"the {kind} swing-up of t_f = {float(tf):g} s (winding {winding}) moves the cart "
            f"to {farthest:+.3f} m, past the +-{params.track_half_length:g} m track's "
            f"re-planning bound, and no swing-up within that bound was found "
            f"({reference.extra['not_held']}): its tracking has little room on the track",
            stacklevel=2)
    if abs(farthest) > params.track_half_length:
        warnings.warn(
            f"the {kind} swing-up of t_f = {float(tf):g} s (winding {winding}) moves the cart "
            f"to {farthest:+.3f} m, off the track of +-{params.track_half_length:g} m: "
            f"tracking it leaves the track; choose another t_f or winding "
            f"(`dip-swingup solve --tf T --winding W` reports the cart range)", stacklevel=2)
    return reference


#: While a reference choice solves its candidates: the perf_counter time by which all of them
#: must be solved, so that the choice over N windings has one time budget, not N.
_REFERENCE_DEADLINE: list = []


@contextmanager
def _one_time_budget(seconds: float):
    """Every reference solved inside shares one budget of ``seconds`` (nested: the first)."""
    outer = bool(_REFERENCE_DEADLINE)
    if not outer:
        _REFERENCE_DEADLINE.append(time.perf_counter() + seconds)
    try:
        yield
    finally:
        if not outer:
            _REFERENCE_DEADLINE.clear()


@lru_cache(maxsize=16)
def _solved_reference(kind: str, tf: float, params: PendulumParams, winding):
    if kind == "inversion":
        from controllers.optimal.inversion import solve_inversion

        return solve_inversion(tf, params,
                               winding=None if winding in ("best", "paper") else winding)
    if kind == "optimal":
        from controllers.optimal.swingup import (DEFAULT_TIME_LIMIT, SwingupSettings, solve,
                                                 solve_windings)
        from controllers.optimal.trajectory import Trajectory

        settings = SwingupSettings.for_pendulum(params)
        limit = DEFAULT_TIME_LIMIT
        if _REFERENCE_DEADLINE:
            limit = _REFERENCE_DEADLINE[0] - time.perf_counter()
            if limit <= 0:
                raise SolverDidNotConverge("swing-up pipeline", tf, float("nan"), 0,
                                           f"winding {winding} not tried: the reference "
                                           f"choice's time limit of {DEFAULT_TIME_LIMIT:g} s "
                                           f"ran out")
        if winding == "paper":
            extremal = solve(tf, params, winding=(1,) * params.n_links, library=False,
                             settings=settings, time_limit=limit)
            return _kept_on_track(extremal, params)
        if winding != "best":
            return _kept_on_track(solve(tf, params, winding=winding, settings=settings,
                                        time_limit=limit), params)
        cheapest, per_winding = solve_windings(tf, params, winding=winding, settings=settings,
                                               time_limit=limit)
        held = _kept_on_track(cheapest, params)
        if held is cheapest:  # within the bound: no held swing-up can cost less
            return held
        others = [_kept_on_track(tr, params) for tr in per_winding.values()
                  if isinstance(tr, Trajectory) and tr is not cheapest
                  and (tr.cost < held.cost or "not_held" in held.extra)]
        return min([held] + [tr for tr in others if "not_held" not in tr.extra],
                   key=lambda tr: ("not_held" in tr.extra, tr.cost))
    raise ValueError(f"unknown reference kind {kind!r}; use 'optimal' or 'inversion'")


def _kept_on_track(extremal, params: PendulumParams):
    """The reference to track for an optimal extremal: the extremal itself, or where its cart
    goes past the re-plans' bound (:data:`controllers.optimal.replan.DEFAULT_CART_FRACTION`
    of the track) the cheapest swing-up that keeps within it
    (:func:`controllers.optimal.direct.held_on_track`); a tracking controller needs that
    room for its error, and its re-plans hold the same bound. Where no such swing-up is
    found, the extremal, with ``extra["not_held"]`` saying why."""
    from controllers.optimal.direct import held_on_track
    from controllers.optimal.replan import DEFAULT_CART_FRACTION

    try:
        return held_on_track(extremal, DEFAULT_CART_FRACTION * params.track_half_length)
    except SolverDidNotConverge as exc:
        why = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return replace(extremal, extra={**extremal.extra, "not_held": why})


@lru_cache(maxsize=16)
def _tvlqr_design(kind: str, tf: float, dt: float, params: PendulumParams, winding,
                  initial_weights: bool = False):
    """The catalog's TVLQR design, with the friction-robust balance gain where tuned."""
    from controllers.tracking.tvlqr import (INITIAL_EXCURSIONS, TVLQRSettings, bryson_weights,
                                            design_tvlqr, friction_robust_balance_gain,
                                            with_balance_gain)

    settings = TVLQRSettings.for_pendulum(params)
    Q, R = (bryson_weights(**INITIAL_EXCURSIONS, n_links=params.n_links) if initial_weights
            else (None, None))
    design = design_tvlqr(reference_trajectory(kind, tf, params, winding), dt=dt, Q=Q, R=R,
                          settings=settings)
    gain = friction_robust_balance_gain(design, params, settings)
    return design if gain is None else with_balance_gain(design, gain)


def scenario_winding(scenario: dict):
    """The scenario's reference winding as :func:`reference_trajectory` takes it (a tuple, or
    ``"paper"``/``"best"``); ``"robust"`` is the winding
    :func:`dip_swingup.winding_choice.choose_winding` chooses for the scenario."""
    winding = scenario["winding"]
    if winding == "robust":
        return winding_choice(scenario).winding
    return winding if isinstance(winding, str) else tuple(winding)


def winding_choice(scenario: dict, trials: int | None = None, *, recorded: bool = True):
    """The winding ``"robust"`` stands for in a scenario, with its figures.

    :func:`dip_swingup.winding_choice.choose_winding` with the catalog's references, TVLQR
    designs and ``tvlqr`` as the screening's tracker. Made once per scenario content (the
    winding, name and description aside) and number of screening trials: a shipped
    scenario's choice is read from the shipped record, any other is made on first use and
    kept in the cache folder (:func:`dip_swingup.winding_choice.recorded_choice`), and once
    per process it is held in memory.

    Parameters
    ----------
    scenario : dict
        A validated scenario or family.
    trials : int, optional
        Screening trials per reference, at most (default
        :data:`dip_swingup.winding_choice.SCREENING_TRIALS`).
    recorded : bool
        Use and keep recorded choices (default). False makes the choice afresh and records
        nothing.

    Returns
    -------
    dip_swingup.winding_choice.WindingChoice
    """
    from dip_swingup.winding_choice import SCREENING_TRIALS

    key = json.dumps({k: v for k, v in scenario.items() if k != "winding"}, sort_keys=True,
                     default=str)
    return _winding_choice(key, SCREENING_TRIALS if trials is None else trials, recorded)


@lru_cache(maxsize=32)
def _winding_choice(key: str, trials: int, recorded: bool):
    from dip_env.bench import validate_scenario
    from dip_swingup.winding_choice import (SCREENING_LOOK, choice_key, choose_winding,
                                            record_choice, recorded_choice)

    scenario = validate_scenario(json.loads(key))
    digest = choice_key(scenario, trials, SCREENING_LOOK)
    if recorded:
        choice = recorded_choice(digest)
        if choice is not None:
            return choice
    from controllers.optimal.swingup import DEFAULT_TIME_LIMIT

    with _one_time_budget(DEFAULT_TIME_LIMIT):  # for the candidates together, as "best" has
        choice = choose_winding(
            scenario, trials=trials, look=SCREENING_LOOK,
            reference=lambda tf, params, winding: reference_trajectory("optimal", tf, params,
                                                                       winding),
            design=lambda tf, dt, params, winding: _tvlqr_design("optimal", tf, dt, params,
                                                                 winding),
            tracker=lambda pinned: make_controller("tvlqr", pinned))
    if recorded:
        record_choice(digest, choice, scenario["name"])
    return choice


def resolve_winding(scenario: dict) -> dict:
    """The scenario with ``winding: robust`` replaced by the chosen winding
    (:func:`winding_choice`); any other scenario as it is."""
    if scenario.get("winding") != "robust":
        return scenario
    return {**scenario, "winding": list(winding_choice(scenario).winding)}


def _design_inputs(scenario: dict, kind: str = "optimal", initial_weights: bool = False):
    """(params, control period, delay steps, reference, TVLQR design) for a nominal scenario."""
    dt = scenario["control_period"]
    params = scenario_params(scenario)
    tf = float(scenario["tf"])
    trajectory = reference_trajectory(kind, tf, params, scenario_winding(scenario))
    design = _tvlqr_design(kind, tf, float(dt), params, scenario_winding(scenario),
                           initial_weights)
    return params, dt, int(round(scenario["delay"] / dt)), trajectory, design


# --- the catalog, in the order the README's tables list it -------------------------------
@register("tvlqr", summary="TVLQR on the optimal (indirect) swing-up, then LQR balance (for "
          "the triple, a gain robust to joint 3's friction); tuned weights, delay "
          "compensation", reads=("encoders", "rates"))
def _tvlqr(scenario):
    from controllers.tracking.tvlqr import TVLQRController

    _, _, delay_steps, trajectory, design = _design_inputs(scenario)
    return TVLQRController(trajectory, design=design, delay_steps=delay_steps)


@register("tvlqr-initial", summary="tvlqr with the first, hand-picked weights",
          reads=("encoders", "rates"))
def _tvlqr_initial(scenario):
    from controllers.tracking.tvlqr import TVLQRController

    _, _, delay_steps, trajectory, design = _design_inputs(scenario, initial_weights=True)
    return TVLQRController(trajectory, design=design, delay_steps=delay_steps)


@register("tvlqr-kf", summary="tvlqr reading only the encoders; rates from a Kalman filter on "
          "the sampled linearisation", reads=("encoders",))
def _tvlqr_kf(scenario):
    from controllers.estimation.kalman import KalmanSettings, PositionKalmanEstimator
    from controllers.tracking.tvlqr import TVLQRController

    params, _, delay_steps, trajectory, design = _design_inputs(scenario)
    settings = KalmanSettings.for_pendulum(params)
    controller = TVLQRController(trajectory, design=design, delay_steps=delay_steps)
    n = params.n_links
    pos_std = [scenario["position_noise"][0]] + [scenario["position_noise"][1]] * n
    quant = [scenario["quantization"][0]] + [scenario["quantization"][1]] * n
    # A floor keeps the filter well posed on a noise-free scenario.
    pos_std = [max(s, 1e-4) for s in pos_std]
    controller.estimator = PositionKalmanEstimator(
        controller.design, position_std=pos_std, quantization=quant,
        accel_std=settings.accel_std, initial_rate_variance=settings.initial_rate_variance)
    controller.reset()
    return controller


@register("tvlqr-adaptive", summary="tvlqr for 0.5 s, then identification of the pendulum "
          "from that swing and a re-planned optimal remainder, tracked by a new TVLQR",
          reads=("encoders", "rates"))
def _tvlqr_adaptive(scenario):
    from controllers.tracking.adaptive import AdaptiveSettings, ReplanningTVLQRController
    from controllers.tracking.tvlqr import TVLQRSettings

    params, _, delay_steps, trajectory, design = _design_inputs(scenario)
    # The design's balance gain is already the friction-robust one where tuned
    # (_tvlqr_design); the re-planned designs keep it.
    robust = TVLQRSettings.for_pendulum(params).friction_robust_joint is not None
    return ReplanningTVLQRController(trajectory, design, delay_steps=delay_steps,
                                     settings=AdaptiveSettings.for_pendulum(params),
                                     balance_gain=design.balance.K if robust else None)


@register("tvlqr-rig", summary="tvlqr-adaptive for a rig: encoders only; a Kalman filter with "
          "a cart disturbance observer, identification from smoothed encoder records with any "
          "push fitted out, re-planned twice (the DIP), the motor lag in the model, a balance "
          "dithered against joint friction that switches to the actuator delay identified "
          "after the catch (the DIP)", reads=("encoders",))
def _tvlqr_rig(scenario):
    from controllers.tracking.rig import RigController, RigSettings

    params, dt, delay_steps, trajectory, design = _design_inputs(scenario)
    n = params.n_links
    pos, quant = scenario["position_noise"], scenario["quantization"]
    settings = RigSettings.for_pendulum(params, tf=float(scenario["tf"]), dt=float(dt))
    return RigController(trajectory, design, settings, delay_steps=delay_steps,
                         force_lag=scenario["force_lag"], position_std=[pos[0]] + [pos[1]] * n,
                         quantization=[quant[0]] + [quant[1]] * n)


@register("feedforward", summary="the optimal feedforward u*(t) alone, open loop", reads=())
def _feedforward(scenario):
    from controllers.tracking.tvlqr import TVLQRController

    _, _, _, trajectory, design = _design_inputs(scenario)
    return TVLQRController(trajectory, design=design, feedback=False)


@register("tvlqr-inversion", summary="TVLQR on the inversion-based trajectory (the paper's "
          "baseline)", reads=("encoders", "rates"), reference="inversion")
def _tvlqr_inversion(scenario):
    from controllers.tracking.tvlqr import TVLQRController

    _, _, delay_steps, trajectory, design = _design_inputs(scenario, "inversion")
    return TVLQRController(trajectory, design=design, delay_steps=delay_steps)


def _policy(directory: str, scenario: dict):
    """A committed policy of ``controllers/rl/policies``, refused on another pendulum."""
    from controllers.rl import DEFAULT_POLICY_DIR, load_policy_controller

    controller = load_policy_controller(DEFAULT_POLICY_DIR.parent / directory)
    try:
        controller.check_scenario(scenario)
    except ValueError as exc:
        raise ControllerUnavailable(str(exc)) from exc
    return controller


@register("rl", summary="the committed Stable-Baselines3 SAC policy (nominal pendulum)",
          reads=("encoders", "rates"), extra="rl", reference=None)
def _rl(scenario):
    return _policy("sac_dip", scenario)


@register("rl-lab", summary="SBX CrossQ policy trained with domain randomisation on lab, "
          "encoder-only", reads=("encoders",), extra="rl", reference=None)
def _rl_lab(scenario):
    return _policy("crossq_dip_lab", scenario)


#: The catalog's controllers, in the order the README's tables list them.
CONTROLLERS = tuple(entry.info for entry in _CATALOG.values())

#: Their names.
CONTROLLER_NAMES = tuple(info.name for info in CONTROLLERS)


# --- a user's controllers: module:attribute names and entry points ------------------------
def _summary(obj) -> str:
    doc = inspect.getdoc(obj)
    return doc.strip().splitlines()[0] if doc and doc.strip() else "(no docstring)"


def _user_entry(name: str, obj, source: str, where: str) -> _Entry:
    """The entry of a user's class or factory function, refused unless it can be one."""
    if inspect.isclass(obj):
        missing = [m for m in ("reset", "act") if not callable(getattr(obj, m, None))]
        if missing:
            raise ValueError(f"controller {name!r}: {where} is a class without "
                             f"{' and '.join(m + '()' for m in missing)}, so it does not follow "
                             f"dip_env.protocols.Controller (reset(), act(t, observation))")
    elif not callable(obj):
        raise ValueError(f"controller {name!r}: {where} is a {type(obj).__name__}, neither a "
                         f"Controller class nor a factory function taking the scenario")
    return _Entry(ControllerInfo(name, _summary(obj), None, None, source), obj, None)


def _import_attribute(name: str):
    """The object a ``module:attribute`` name points at, or a ValueError saying why not."""
    module_name, _, attribute = name.partition(":")
    if not module_name or not attribute:
        raise ValueError(f"controller {name!r}: a user's controller is named "
                         f"module:attribute, e.g. my_pkg.my_module:MyController")
    try:
        obj = importlib.import_module(module_name)
    except Exception as exc:  # noqa: BLE001 - whatever the import raised, say it in one line
        raise ValueError(f"controller {name!r}: module {module_name!r} does not import "
                         f"({type(exc).__name__}: {exc})") from exc
    for part in attribute.split("."):
        if not hasattr(obj, part):
            raise ValueError(f"controller {name!r}: module {module_name!r} has no attribute "
                             f"{attribute!r}")
        obj = getattr(obj, part)
    return obj


def _entry_points() -> dict:
    """The installed entry points of :data:`ENTRY_POINT_GROUP` not shadowed by the catalog."""
    points = importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)
    return {ep.name: ep for ep in points if ep.name not in _CATALOG}


def _from_entry_point(ep) -> _Entry:
    where = f"entry point {ep.name!r} = {ep.value!r}"
    try:
        obj = ep.load()
    except Exception as exc:  # noqa: BLE001 - a broken package must not pass unexplained
        raise ValueError(f"controller {ep.name!r}: {where} does not load "
                         f"({type(exc).__name__}: {exc})") from exc
    return _user_entry(ep.name, obj, "entry point", where)


def _entry(name: str) -> _Entry:
    if not isinstance(name, str):
        raise ValueError(f"a controller name must be a string, got {name!r}")
    if name in _CATALOG:
        return _CATALOG[name]
    points = _entry_points()
    if name in points:
        return _from_entry_point(points[name])
    if ":" in name:
        return _user_entry(name, _import_attribute(name), "module:attribute", name)
    known = list(CONTROLLER_NAMES) + sorted(points)
    raise ValueError(f"unknown controller {name!r}; known: {', '.join(known)}; or a user's "
                     f"controller as module:attribute")


def controller_info(name: str) -> ControllerInfo:
    """What a controller name stands for: the catalog's, an entry point's or a user's.

    Raises
    ------
    ValueError
        For an unknown name (the message lists the known ones), a module that does not
        import, an attribute that does not exist, or an object that is neither a
        :class:`dip_env.protocols.Controller` class nor a function.
    """
    return _entry(name).info


def controller_names() -> tuple[str, ...]:
    """The catalog's names, then those of the installed entry points (:data:`ENTRY_POINT_GROUP`).

    A ``module:attribute`` name is not listed: any importable one is accepted.
    """
    return CONTROLLER_NAMES + tuple(sorted(_entry_points()))


def entry_point_controllers() -> tuple[ControllerInfo, ...]:
    """The controllers installed packages add through :data:`ENTRY_POINT_GROUP`, by name.

    One that cannot be loaded is listed with the reason as its summary.
    """
    out = []
    for name, ep in sorted(_entry_points().items()):
        try:
            out.append(_from_entry_point(ep).info)
        except ValueError as exc:
            out.append(ControllerInfo(name, f"(cannot be used: {exc})", None, None,
                                      "entry point"))
    return tuple(out)


# --- building ------------------------------------------------------------------------------
def controller_reference(name: str, scenario: dict) -> ReferenceTrajectory | None:
    """The swing-up reference a controller tracks, or None (``rl``, ``rl-lab``, a user's).

    Parameters
    ----------
    name : str
        A catalog name, an entry point's name or ``module:attribute``.
    scenario : dict
        A validated scenario (its ``tf`` is the swing-up time).
    """
    kind = _entry(name).reference
    if kind is None:
        return None
    return reference_trajectory(kind, float(scenario["tf"]), scenario_params(scenario),
                                scenario_winding(scenario))


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def make_controller(name: str, scenario: dict) -> Controller:
    """A fresh controller for a validated scenario (its t_f, control period and delay).

    Parameters
    ----------
    name : str
        One of :data:`CONTROLLER_NAMES`, an entry point's name (:data:`ENTRY_POINT_GROUP`),
        or ``module:attribute`` naming a :class:`dip_env.protocols.Controller` class whose
        constructor takes the scenario, or a factory function taking it.
    scenario : dict
        From :func:`dip_env.bench.load_scenario`; for a family (ranges), the
        controller is designed for (and a user's is given)
        :func:`dip_env.bench.nominal_scenario`.

    Returns
    -------
    dip_env.protocols.Controller

    Raises
    ------
    ValueError
        For an unknown name, a user's module that does not import, an attribute that does
        not exist, or an object (or what a factory returned) that does not follow the
        protocol.
    ControllerUnavailable
        When the controller cannot be built for this scenario, with a one-line reason: no
        swing-up found at the scenario's t_f, ``rl``/``rl-lab`` on a pendulum that is not
        the committed policy's (``dip``), a missing extra (the message says what to
        install), a package a user's controller imports that is not installed.
    ImportError
        When a catalog controller that needs no extra fails to import its own code (a bug).
    """
    from dip_swingup.winding_choice import NoCandidate

    entry = _entry(name)
    try:
        # "robust" is chosen on the family itself (its screening draws trials), before its
        # middle.
        scenario = resolve_winding(scenario)
        # A family's ranges are drawn per trial; a controller is designed for their middle.
        scenario = nominal_scenario(scenario)
        controller = entry.factory(scenario)
    except NoCandidate as exc:
        reason, cause = str(exc), exc
    except ControllerUnavailable as exc:
        reason, cause = str(exc), exc
    except SolverDidNotConverge as exc:
        reason, cause = f"no swing-up found at t_f = {float(scenario['tf']):g} s ({exc})", exc
    except ImportError as exc:
        # A missing extra, or a user's controller missing a package of its own; any other
        # failed import is a bug and must not pass for an unavailable controller.
        extra = entry.info.extra
        if extra is None and not (entry.info.source != "catalog"
                                  and isinstance(exc, ModuleNotFoundError)):
            raise
        hint = f"; install the '{extra}' extra: pip install \".[{extra}]\"" if extra else ""
        reason, cause = f"a package it needs is missing{hint} ({exc})", exc
    else:
        if not isinstance(controller, Controller):
            raise ValueError(f"controller {name!r} built a {type(controller).__name__}, which "
                             f"does not follow dip_env.protocols.Controller (reset(), "
                             f"act(t, observation))")
        return controller
    raise ControllerUnavailable(_one_line(
        f"{name} cannot be built for scenario {scenario['name']!r}: {reason}")) from cause
