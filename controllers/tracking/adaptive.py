"""TVLQR that identifies the pendulum during the swing and re-plans the rest for it.

TVLQR around a trajectory that is optimal for the nominal model stops working
when the real pendulum differs by about 10% (the robustness sweep): the
reference is then not a solution of the real dynamics, and the feedback spends
the track and the force on pulling the pendulum onto it. This controller

1. tracks the nominal reference with TVLQR up to ``identify_at``, recording
   the states it sees and the forces it applied;
2. estimates the lumped parameters from that record
   (:func:`controllers.estimation.identification.identify_lumped`, with the nominal model
   as the prior and the reference's states as instrumental variables);
3. predicts, with the identified model and the running controller, the state at
   ``switch_at`` = ``identify_at`` + ``replan_lead``; ``replan_lead`` is the time the
   computation may take on a real rig (the prediction is what makes that honest);
4. re-plans the minimum-effort remainder from that state to the upright at t_f
   for the identified model (:func:`controllers.optimal.replan.replan`, cart kept inside
   90% of the track, force within the actuator limit), designs a new TVLQR
   along it with the identified model, and switches to it at ``switch_at``;
   the balance LQR after t_f is the identified model's too;
5. from then on adds the identified Coulomb friction of the cart,
   F_c tanh(x' / v_s), to the force (the model the plan uses has none); the
   tanh with v_s = ``friction_smoothing`` keeps rate noise near x' = 0 from
   chattering the compensation.

If the estimate has no physical realisation or the re-plan does not converge,
the controller keeps the nominal TVLQR and records why in ``last_event``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dip_env.model import ChainDynamics, PendulumParams, params_from_lumped, wrap_angle_error
from dip_env.model.scales import pendulum_scales
from dip_env.observation import observation_from_state, state_from_observation

from controllers.derived import scaled_replan_interval, scaling
from controllers.errors import SolverDidNotConverge
from controllers.estimation.identification import momentum_regressor, identify_lumped
from controllers.optimal.lumped import LumpedDynamics
from controllers.tracking.background import BackgroundWork, RunsBackgroundWork
from controllers.optimal.replan import (DEFAULT_CART_FRACTION, mesh_intervals, reference_duals,
                                        replan, replan_problem, shifted_guess, widened_cart_limit)
from controllers.tracking.tvlqr import (REPLAN_DESIGN_SUBSTEPS, TVLQRController, bryson_weights,
                                       design_tvlqr, prepare_replan_design, with_balance,
                                       with_balance_gain)
from controllers.tuning import load_settings

__all__ = ["ReplanningTVLQRController", "AdaptiveSettings"]

#: RK4 steps per control period of the prediction to the switch.
_PREDICT_SUBSTEPS = 5


@dataclass(frozen=True)
class AdaptiveSettings:
    """The tuned times and mesh of :class:`ReplanningTVLQRController`.

    The defaults are the DIP's; :meth:`for_pendulum` loads the values tuned for a shipped
    pendulum (``controllers/tuned/<pendulum>/adaptive.yaml``; why these values:
    ``docs/design/tracking_tuning.md``), or :meth:`derived` for any other.

    Attributes
    ----------
    identify_at : float
        Time (s) at which the swing so far is used to identify the model.
    replan_lead : float
        Time (s) from the identification to the switch to the re-planned TVLQR: what the
        identification, prediction, re-plan and design may take on a real rig.
    replan_interval : float or None
        Length (s) of the re-planning mesh's collocation intervals; None for
        :func:`controllers.optimal.replan.default_interval` of the pendulum's N (10 ms for
        two links). A coarser mesh solves faster, to fit the re-plan into ``replan_lead``.
    friction_smoothing : float
        v_s (m/s) of the cart friction compensation F_c tanh(x' / v_s).
    coulomb_prior_std : float
        Prior standard deviation (N) of the cart's Coulomb friction in the identification
        (:func:`controllers.estimation.identification.identify_lumped`, whose default the
        DIP's tuning used).
    """

    identify_at: float = 0.5
    replan_lead: float = 0.15
    replan_interval: float | None = None
    friction_smoothing: float = 0.05
    coulomb_prior_std: float = 2.0

    def __post_init__(self):
        checks = (("identify_at", "a positive time (s)", lambda v: v > 0),
                  ("replan_lead", "a non-negative time (s)", lambda v: v >= 0),
                  ("replan_interval", "a positive time (s) or None", lambda v: v > 0),
                  ("friction_smoothing", "a positive rate (m/s)", lambda v: v > 0),
                  ("coulomb_prior_std", "a positive force (N)", lambda v: v > 0))
        for name, kind, ok in checks:
            value = getattr(self, name)
            if value is None and name == "replan_interval":
                continue
            if (isinstance(value, bool) or not isinstance(value, (int, float))
                    or not np.isfinite(value) or not ok(value)):
                raise ValueError(f"AdaptiveSettings.{name} must be {kind}, got {value!r}")
            object.__setattr__(self, name, float(value))

    @classmethod
    def for_pendulum(cls, params: PendulumParams) -> "AdaptiveSettings":
        """The settings of a pendulum (:func:`controllers.tuning.load_settings`): its tuned
        file's, or those :meth:`derived` from the reference's."""
        return load_settings(cls, params, "adaptive")

    @classmethod
    def derived(cls, params: PendulumParams, reference: PendulumParams,
                tuned: "AdaptiveSettings") -> "AdaptiveSettings":
        """The settings of a pendulum nobody tuned, from those tuned for ``reference``.

        The times ``identify_at`` and ``replan_lead`` by the time scale, 1 / natural
        frequency; ``replan_interval`` by the re-plan's work per node
        (:func:`controllers.derived.scaled_replan_interval`); ``friction_smoothing`` (m/s) by track
        x natural frequency; ``coulomb_prior_std`` (N) by the weight, as the rig's force priors
        (:mod:`controllers.derived`).
        """
        s = scaling(params, reference)
        return cls(identify_at=tuned.identify_at * s.time, replan_lead=tuned.replan_lead * s.time,
                   replan_interval=scaled_replan_interval(tuned.replan_interval, s),
                   friction_smoothing=tuned.friction_smoothing * s.speed,
                   coulomb_prior_std=tuned.coulomb_prior_std * s.force)


@dataclass(frozen=True)
class _Replanned:
    """What a re-plan produced: its event, the identification, the plan and its tracker."""

    event: str
    identified: object = None
    plan: object = None
    tracker: object = None

    @property
    def failed(self) -> bool:
        return self.tracker is None


class ReplanningTVLQRController(RunsBackgroundWork):
    """Nominal TVLQR, then identification and a re-planned TVLQR for the identified model.

    Parameters
    ----------
    trajectory : controllers.optimal.trajectory.Trajectory
        The nominal optimal swing-up.
    design : controllers.tracking.tvlqr.TVLQRResult
        TVLQR along it (its dt is the control period).
    delay_steps : int
        Known actuation delay in control periods.
    settings : AdaptiveSettings, optional
        Identification time, lead, re-planning mesh and friction smoothing; default
        :meth:`AdaptiveSettings.for_pendulum` of the trajectory's pendulum.
    Q, R : optional
        Weights of the new TVLQR (default: those of ``design``).
    identification : dict, optional
        Keyword arguments of :func:`controllers.estimation.identification.identify_lumped`;
        ``coulomb_prior_std`` defaults to the settings'.
    friction_compensation : bool
        Add the identified cart Coulomb friction after the switch (default True).
    cart_limit : float, optional
        ``|x|`` bound (m) of the re-planned cart path; default 90% of the track
        (:func:`controllers.optimal.replan.replan`), widened where the reference's remainder
        or the predicted start go beyond it
        (:func:`controllers.optimal.replan.widened_cart_limit`). A bound given here is kept: a
        re-plan that cannot hold it does not converge, and the nominal plan goes on.
    balance_excursions : dict, optional
        Bryson excursions (:func:`controllers.tracking.tvlqr.bryson_weights` keywords) of the
        balance regulator after t_f, for the nominal and the re-planned TVLQR (whose
        gains then lead into it, :func:`controllers.tracking.tvlqr.with_balance`); default
        that of ``design`` (its Q and R).
    balance_gain : ndarray, shape (2(N+1),), optional
        Gain of the balance regulator after t_f, for the nominal and every re-planned
        TVLQR (:func:`controllers.tracking.tvlqr.with_balance_gain`), e.g. the nominal model's
        :func:`controllers.tracking.lqr.damping_robust_gain`; default that of the balance LQR
        (of the identified model, after a re-plan).

    Attributes
    ----------
    last_event : str
        What happened at the last re-plan ("replanned", or why not).
    plan : controllers.optimal.trajectory.Trajectory or None
        The re-planned remainder of the current episode.
    identified : controllers.estimation.identification.IdentificationResult or None
    replan_seconds : float
        Wall time (s) that identification, prediction, re-planning and the new
        TVLQR design took in this episode (NaN before ``identify_at``); on a real
        rig it must stay below ``replan_lead``.
    replan_duals : controllers.optimal.replan.ReplanDuals or None
        IPOPT's starting multipliers of the re-plan: those of the reference's own re-plan
        (:func:`controllers.optimal.replan.reference_duals`), solved in the constructor.
    """

    def __init__(self, trajectory, design, *, delay_steps: int = 0,
                 settings: AdaptiveSettings | None = None, Q=None, R=None,
                 identification: dict | None = None, friction_compensation: bool = True,
                 cart_limit: float | None = None, balance_excursions: dict | None = None,
                 balance_gain=None):
        settings = (settings if settings is not None
                    else AdaptiveSettings.for_pendulum(trajectory.params))
        if not isinstance(settings, AdaptiveSettings):
            raise TypeError(f"settings must be an AdaptiveSettings, got {type(settings).__name__}")
        self.settings = settings
        identify_at, lead = settings.identify_at, settings.replan_lead
        self.cart_limit = None if cart_limit is None else float(cart_limit)
        if self.cart_limit is not None and not 0 < self.cart_limit < trajectory.params.track_half_length:
            raise ValueError(f"cart_limit must lie inside the track (0, "
                             f"{trajectory.params.track_half_length}) m, got {cart_limit}")
        self.balance_weights = (None if balance_excursions is None else
                                bryson_weights(**balance_excursions,
                                               n_links=trajectory.params.n_links))
        if self.balance_weights is not None:
            design = with_balance(design, ChainDynamics(trajectory.params), *self.balance_weights)
        self.balance_gain = None
        if balance_gain is not None:
            design = with_balance_gain(design, balance_gain)  # checks the gain
            self.balance_gain = design.balance.K
        self.nominal = TVLQRController(trajectory, design=design, delay_steps=delay_steps)
        self.trajectory = trajectory
        self.params = trajectory.params
        self.dt = design.dt
        self.delay_steps = int(delay_steps)
        k_id = int(round(identify_at / self.dt))
        k_switch = int(round((identify_at + lead) / self.dt))
        steps = design.steps
        if not (0 < k_id <= k_switch < steps - 10):
            raise ValueError(f"need 0 < identify_at <= identify_at + replan_lead < t_f - 10 dt, "
                             f"got identify_at={identify_at}, replan_lead={lead}, "
                             f"t_f={trajectory.tf}")
        self.k_identify, self.k_switch = k_id, k_switch
        self.Q = design.Q if Q is None else Q
        self.R = design.R if R is None else R
        self.identification = {"coulomb_prior_std": settings.coulomb_prior_std,
                               **(identification or {})}
        self.friction_compensation = bool(friction_compensation)
        self.friction_smoothing = settings.friction_smoothing
        horizon = trajectory.tf - k_switch * self.dt
        replan_interval = settings.replan_interval
        if replan_interval is not None and not replan_interval <= horizon / 20:
            raise ValueError(f"AdaptiveSettings.replan_interval must be at most 1/20 of the "
                             f"re-planned horizon {horizon:.3f} s, got {replan_interval}")
        self.replan_intervals = mesh_intervals(horizon, self.params.n_links, replan_interval)
        t_switch = k_switch * self.dt
        self.replan_duals = reference_duals(
            trajectory, t_switch, self.replan_intervals,
            cart_limit=self._replan_cart_limit(trajectory.state(t_switch)[0]))
        self.background = BackgroundWork(self.dt)
        self._prepare()
        self.reset()

    def _prepare(self):
        """Build what a re-plan uses in this process (the NLP, the regressor, the compiled
        model and its buffers), so that the first re-plan does not: in the constructor, and
        again where the controller is unpickled (a benchmark's worker process)."""
        horizon = self.trajectory.tf - self.k_switch * self.dt
        replan_problem(self.params, horizon, self.replan_intervals)
        momentum_regressor(self.params.n_links, float(self.params.gravity))
        pendulum_scales(self.params)  # the identification's damping unit (cached)
        model = LumpedDynamics(self.params)
        x = self.trajectory.state(0.0)
        model.rk4(x, np.zeros(2 * _PREDICT_SUBSTEPS + 1), self.dt / _PREDICT_SUBSTEPS)
        prepare_replan_design(model, x, horizon, self.dt)


    def reset(self):
        """Start a new episode on the nominal plan."""
        self.nominal.reset()
        self._active = self.nominal
        self._offset = 0
        self._pending = self._pending_job = None
        self._states, self._commands = [], []
        self.last_event = "nominal"
        self.plan = None
        self.identified = None
        self.replan_seconds = float("nan")
        self._background_seconds = 0.0
        self.background.reset()

    def diagnostics(self) -> dict:
        """What the last episode's re-plan did (strict JSON; None where nothing happened).

        Returns
        -------
        dict
            ``event`` (str: "nominal" before ``identify_at``, "replanned", or why
            not), ``replan_seconds`` (wall time of identification, prediction,
            re-plan and design, s), ``switch_time`` (s) and
            ``J_replanned_remainder`` (N^2 s).
        """
        return {"event": self.last_event,
                "replan_seconds": (self.replan_seconds if np.isfinite(self.replan_seconds)
                                   else None),
                "switch_time": self.k_switch * self.dt,
                "J_replanned_remainder": self.plan.cost if self.plan is not None else None}

    @property
    def background_lead(self) -> float:
        """Time (s) from identification to the switch: what the re-plan may take on a rig."""
        return (self.k_switch - self.k_identify) * self.dt

    def _applied_forces(self, commands, count):
        """Forces held over the first ``count`` intervals: the commands, delayed."""
        cmds = np.asarray(commands[:max(0, count - self.delay_steps)], float)
        return np.concatenate([np.zeros(min(count, self.delay_steps)), cmds])[:count]

    def _identify(self, states, forces):
        """(identification result, model), or (None, the reason it was rejected)."""
        # The reference the swing follows is a noise-free instrument for the noisy regressors.
        reference = self.trajectory.state(np.arange(states.shape[0]) * self.dt)
        identified = None
        try:
            identified = identify_lumped(states, forces, self.dt, self.params,
                                         instruments=reference, **self.identification)
            return identified, params_from_lumped(identified.theta, self.params)
        except ValueError as exc:
            return identified, f"identification rejected: {exc}"

    def _predict(self, dynamics, x, commands, k_from, k_to):
        """State at step k_to from x at k_from under the nominal TVLQR, for the given model."""
        shadow = TVLQRController(self.trajectory, design=self.nominal.design,
                                 delay_steps=self.delay_steps)
        shadow.take_over(commands, k_from)
        pending = list(self._applied_forces(commands, k_from + self.delay_steps)[k_from:])
        h = self.dt / _PREDICT_SUBSTEPS
        for k in range(k_from, k_to):
            obs = observation_from_state(x, self.params.n_links)
            u_cmd = shadow.act(k * self.dt, obs)
            pending.append(u_cmd)
            u = pending.pop(0)
            x = dynamics.rk4(x, np.full(2 * _PREDICT_SUBSTEPS + 1, u), h)
        return x

    def _replan_cart_limit(self, cart_start: float) -> float:
        """The re-plan's cart bound (m) from a start with the cart at ``cart_start`` (m)."""
        if self.cart_limit is not None:
            return self.cart_limit
        # The default margin gives way to what the re-plan must hold.
        t_switch = self.k_switch * self.dt
        horizon = self.trajectory.tf - t_switch
        path = self.trajectory.state(np.linspace(0.0, horizon, 50) + t_switch)[:, 0]
        return widened_cart_limit(DEFAULT_CART_FRACTION * self.params.track_half_length,
                                  cart_start, path, self.params.track_half_length)

    def _replan(self, states, commands) -> "_Replanned":
        """Identify, predict, re-plan and design from a copy of the record (no side effects)."""
        k_id, k_sw = self.k_identify, self.k_switch
        identified, model = self._identify(states, self._applied_forces(commands, k_id))
        if isinstance(model, str):
            return _Replanned(model, identified)
        dynamics = LumpedDynamics(model)
        x_ref = self.trajectory.state(k_id * self.dt)
        x = x_ref + wrap_angle_error(states[-1] - x_ref, self.params.n_dof)
        x_switch = self._predict(dynamics, x, commands, k_id, k_sw)
        horizon = self.trajectory.tf - k_sw * self.dt
        guess = shifted_guess(self.trajectory, k_sw * self.dt)
        try:
            plan = replan(x_switch, horizon, model, guess,
                          cart_limit=self._replan_cart_limit(x_switch[0]),
                          n_intervals=self.replan_intervals, duals=self.replan_duals)
        except SolverDidNotConverge as exc:
            return _Replanned(f"re-plan did not converge: {exc}", identified)
        design = design_tvlqr(plan, dt=self.dt, Q=self.Q, R=self.R, dynamics=dynamics,
                              substeps=REPLAN_DESIGN_SUBSTEPS, balance_weights=self.balance_weights,
                              compiled_riccati=True)
        if self.balance_gain is not None:
            design = with_balance_gain(design, self.balance_gain)
        return _Replanned("replanned", identified, plan,
                          TVLQRController(plan, design=design, delay_steps=self.delay_steps))

    def act(self, t, observation) -> float:
        """Cart force (N) to apply now.

        Parameters
        ----------
        t : float
            Time since reset (s).
        observation : ndarray, shape (3N+2,)
        """
        k = int(round(float(t) / self.dt))
        self._background_seconds = 0.0
        if k <= self.k_identify:
            self._states.append(state_from_observation(observation, self.params.n_links))
        if k == self.k_identify:
            job = self.background.start("replan", k, self.k_switch, lambda states=np.array(
                self._states[:k + 1]), commands=list(self._commands): self._replan(states, commands))
            if not self.background.realtime:
                self._background_seconds = job.seconds
        for job, result in self.background.poll(k):
            self.replan_seconds = job.seconds
            self.last_event, self.identified = result.event, result.identified
            if result.tracker is not None:
                self._pending, self._pending_job, self.plan = result, job, result.plan
        if (self._pending is not None and k >= self.k_switch
                and k < self.nominal.design.steps):  # a plan ready after t_f is dropped
            self._pending.tracker.take_over(self._commands, k - self.k_switch)
            self._active, self._offset = self._pending.tracker, self.k_switch
            self._pending_job.applied = k
            self._pending = None
        u = self._active.act((k - self._offset) * self.dt, observation)
        if self._active is not self.nominal and self.friction_compensation:
            cart_rate = observation[1 + 2 * self.params.n_links]  # x' in the observation
            friction = max(self.identified.cart_coulomb, 0.0) if self.identified is not None else 0.0
            u = float(np.clip(u + friction * np.tanh(cart_rate / self.friction_smoothing),
                              -self.nominal.force_limit, self.nominal.force_limit))
        self._commands.append(u)
        return u

