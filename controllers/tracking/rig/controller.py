"""A swing-up controller for a rig: encoders only, model error, friction, lag, delay and pushes.

On a rig the driver reports encoder counts; the rates it offers are backward
differences of quantised, noisy positions (0.6 rad/s of quantisation noise for a
2048-count encoder at 5 ms). :class:`RigController` never reads them. It builds
on the adaptive controller (:mod:`controllers.tracking.adaptive`) and changes what it is fed
and what it plans with; every lever is a field of its
:class:`~controllers.tracking.rig.settings.RigSettings`, so ``benchmarks/ablate_rig.py`` can
switch them off one at a time (what each was tuned on: ``docs/design/rig_tuning.md``).

1. **Estimation.** Feedback uses the estimate of a Kalman filter on the encoder positions
   (:class:`controllers.estimation.disturbance.DisturbanceKalmanEstimator`), on the tracking
   error along the reference plus one more state, a force disturbance on the cart (friction
   left uncompensated, model error in the cart channel, pushes). The estimated disturbance is
   subtracted from the force: a disturbance observer.
2. **Identification from a smoother.** Identification is offline on a window, so it can look
   ahead: the recorded encoder positions are smoothed and differentiated by a centred
   Savitzky-Golay filter (:func:`controllers.estimation.smoothing.smoothed_states`) before
   :func:`controllers.estimation.identification.identify_lumped`, which also fits one push on
   the cart of unknown force and start (``replan.push_duration``).
3. **The actuator in the model.** The forces that identification and prediction use are the
   commands delayed by the delay and passed through the motor's first-order lag
   (:func:`controllers.tracking.rig.actuator.actuator_forces`); the trackers treat the lag as
   ``round(lag / dt)`` more periods of delay, which their delay compensation predicts across.
4. **Re-planning.** At each time of ``replan.identify_at`` the model is identified on
   everything measured so far, the state ``replan.lead`` ahead predicted, and the remainder
   re-planned (cart within ``replan.cart_limit``) and tracked by a new TVLQR.
5. **A balance designed with the motor** (``balance``; :mod:`controllers.tracking.rig.balance`).
   After t_f the regulator is :func:`controllers.tracking.lqr.actuated_balance_lqr`, designed
   on the model with the assumed delay and lag; the filter is told the lagged force each
   command puts on the cart and trusts the upright linearisation more.
6. **Dither against joint friction** (``dither``). After t_f a fast square wave keeps the
   unactuated joints slipping, which ends the limit cycle their Coulomb friction holds the
   balance in.
7. **The delay identified after the catch** (``balance.delay = "identified"``). Shortly after
   t_f the whole record is identified once for each delay near the assumed one; where the
   cart equation fits best elsewhere, the balance switches to that delay ``replan.lead`` later.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dip_env.model import ChainDynamics, params_from_lumped, wrap_angle_error
from dip_env.model.scales import pendulum_scales
from dip_env.observation import observation_from_state, state_from_observation

from controllers.errors import SolverDidNotConverge
from controllers.estimation.disturbance import DisturbanceKalmanEstimator
from controllers.estimation.identification import identify_lumped, momentum_regressor
from controllers.estimation.smoothing import smoothed_states
from controllers.optimal.lumped import LumpedDynamics
from controllers.optimal.replan import (mesh_intervals, reference_duals, replan, replan_problem,
                                        widened_cart_limit)
from controllers.optimal.trajectory import Trajectory
from controllers.tracking.background import BackgroundWork, RunsBackgroundWork
from controllers.tracking.rig.actuator import Dither, actuator_forces
from controllers.tracking.rig.balance import CatchBalance
from controllers.tracking.rig.settings import RigSettings
from controllers.tracking.tvlqr import (REPLAN_DESIGN_SUBSTEPS, TVLQRController, TVLQRResult,
                                       bryson_weights, design_tvlqr, prepare_replan_design,
                                       with_balance)

__all__ = ["RigController"]

#: RK4 steps per control period of the prediction: enough at 5 ms (2.5 ms steps), and they
#: keep the mid-swing computation inside its lead.
_PREDICT_SUBSTEPS = 2


class _Plan:
    """One tracked plan: its TVLQR tracker, the step it started at and its model."""

    def __init__(self, tracker: TVLQRController, offset: int, trajectory, model, cart_coulomb,
                 actuated=None):
        self.tracker, self.offset, self.trajectory = tracker, offset, trajectory
        self.model, self.cart_coulomb = model, cart_coulomb
        # The balance regulator designed with the actuator (None: the design's own).
        self.actuated = actuated

    def reference_state(self, k_local: int) -> np.ndarray:
        d = self.tracker.design
        return d.x_ref[k_local] if k_local < d.steps else d.balance.x_eq

    def feedforward(self, k_local: int) -> float:
        d = self.tracker.design
        return float(d.u_ref[k_local]) if k_local < d.steps else 0.0


@dataclass(frozen=True)
class _Record:
    """A copy of what the controller recorded up to step k, for background work."""

    k: int
    commands: list
    references: np.ndarray
    positions: np.ndarray
    differenced: np.ndarray
    state: np.ndarray
    plan: _Plan


@dataclass(frozen=True)
class _Replanned:
    """A re-plan's event, the push its identification took out, and the new plan (or None)."""

    event: str
    push: tuple | None = None
    plan: _Plan | None = None

    @property
    def failed(self) -> bool:
        return self.plan is None


@dataclass(frozen=True)
class _DelayFound:
    """What the delay identification found: ``(residuals, delay, regulator)``."""

    delay: tuple

    @property
    def failed(self) -> bool:
        return self.delay[1] is None


class RigController(RunsBackgroundWork):
    """Encoder-only TVLQR that identifies the pendulum and re-plans, with a disturbance observer.

    Parameters
    ----------
    trajectory : controllers.optimal.trajectory.Trajectory
        The nominal optimal swing-up.
    design : controllers.tracking.tvlqr.TVLQRResult
        TVLQR along it (its dt is the control period).
    settings : RigSettings, optional
        Every lever (:mod:`controllers.tracking.rig.settings`); default the defaults. Those
        of ``tvlqr-rig`` for a pendulum are :meth:`RigSettings.for_pendulum`.
    delay_steps : int
        The rig's assumed actuation delay in control periods.
    force_lag : float
        The rig's assumed time constant (s) of the motor's first-order lag.
    position_std, quantization : float or array_like, shape (N+1,)
        The rig's assumed encoder noise and resolution (m, rad), for the filters.

    Attributes
    ----------
    settings : RigSettings
        The settings it was built with.
    events : list of str
        What each scheduled re-plan did in this episode ("replanned" or why not).
    replan_seconds : list of float
        Wall time (s) of each identification, prediction, re-plan and design, and of
        the balance's delay identification.
    pushes : list of tuple
        The push (force N, start s, end s) each identification took out of its
        record (``replan.push_duration``).
    replan_intervals : tuple of int
        K, the collocation intervals of each scheduled re-plan's mesh (one per
        ``replan.interval`` of its horizon, :func:`controllers.optimal.replan.mesh_intervals`).
    replan_duals : dict of int to ReplanDuals or None
        IPOPT's starting multipliers of the re-plan switching at each step: those of the
        reference's own re-plan (:func:`controllers.optimal.replan.reference_duals`).

    Raises
    ------
    ValueError
        For a negative or fractional delay, a negative lag, a cart limit outside the track,
        a re-planning interval over 1/20 of a re-planned horizon, or identifications that do
        not fit the swing: each after 0.1 s and after the
        previous switch, each switch a lead of at least a period later and more than 10
        periods before t_f.
    """

    def __init__(self, trajectory: Trajectory, design: TVLQRResult,
                 settings: RigSettings | None = None, *, delay_steps: int = 0,
                 force_lag: float = 0.0, position_std=1e-3, quantization=0.0):
        settings = RigSettings() if settings is None else settings
        if not isinstance(settings, RigSettings):
            raise ValueError(f"settings must be a RigSettings, got {settings!r}")
        if int(delay_steps) != delay_steps or delay_steps < 0:
            raise ValueError(f"delay_steps must be a non-negative integer, got {delay_steps!r}")
        if not (np.isfinite(force_lag) and force_lag >= 0):
            raise ValueError(f"force_lag must be a non-negative time (s), got {force_lag}")
        self.settings = s = settings
        self.trajectory = trajectory
        self.params = trajectory.params
        self.design = design
        self.dt = dt = design.dt
        self.delay_steps = int(delay_steps)
        self.force_lag = float(force_lag)
        self._rig = dict(delay_steps=delay_steps, force_lag=force_lag,
                         position_std=position_std, quantization=quantization)
        self._model_lag = self.force_lag if s.lag_model else 0.0
        # The trackers' delay compensation predicts across the lag as across a delay.
        lag_steps = int(round(self.force_lag / dt)) if s.lag_model else 0
        self.tracker_delay = self.delay_steps + lag_steps
        nq = self.params.n_dof
        self.position_std = np.broadcast_to(np.asarray(position_std, float), (nq,)).copy()
        self.quantization = np.broadcast_to(np.asarray(quantization, float), (nq,)).copy()
        cart_limit = s.replan.cart_limit
        self.cart_limit = (0.8 * self.params.track_half_length if cart_limit is None
                           else float(cart_limit))
        if not 0 < self.cart_limit < self.params.track_half_length:
            raise ValueError(f"cart_limit must lie inside the track (0, "
                             f"{self.params.track_half_length}) m, got {self.cart_limit}")
        self.identification = dict(s.replan.identification)
        if s.replan.push_duration is not None:
            self.identification = {"pulse_duration": float(s.replan.push_duration),
                                   **self.identification}
        excursions = s.balance.excursions
        self.balance_weights = (None if excursions is None else
                                bryson_weights(**excursions, n_links=self.params.n_links))
        # The design as given stays in self.design (to build variants from); the
        # nominal plan is tracked with the balance regulator of this controller.
        self._nominal_design = (design if self.balance_weights is None else
                                with_balance(design, ChainDynamics(self.params),
                                             *self.balance_weights))
        self.balance = CatchBalance(self.params, s.balance, self.balance_weights, dt=dt,
                                    delay_steps=self.delay_steps, lag=self._model_lag)
        self._nominal_actuated = self.balance.nominal_regulator(design)
        self._dither = Dither(s.dither.amplitude, s.dither.period, dt, self._model_lag)
        times = s.replan.identify_at
        k_lead = int(round(s.replan.lead / dt))
        if k_lead < 1:
            raise ValueError(f"the lead ({s.replan.lead} s) must be at least a control period "
                             f"({dt} s)")
        self._schedule = [(int(round(t / dt)), int(round(t / dt)) + k_lead) for t in times]
        k_delay = design.steps + int(round(float(s.balance.delay_after) / dt))
        self._delay_schedule = ((k_delay, k_delay + k_lead) if s.balance.delay == "identified"
                                else None)
        previous = 0
        for k_id, k_sw in self._schedule:
            if not (previous <= k_id and k_id > 20 and k_sw < design.steps - 10):
                raise ValueError(f"need 0.1 s < identify_at, each after the previous switch, and "
                                 f"identify_at + lead < t_f - 10 dt; got identify_at={times}, "
                                 f"lead={s.replan.lead}, t_f={trajectory.tf}")
            previous = k_sw
        horizons = [trajectory.tf - k_sw * dt for _, k_sw in self._schedule]
        if s.replan.interval is not None and not s.replan.interval <= min(horizons) / 20:
            raise ValueError(f"ReplanSettings.interval must be at most 1/20 of the shortest "
                             f"re-planned horizon {min(horizons):.3f} s, got {s.replan.interval}")
        self.replan_intervals = tuple(mesh_intervals(h, self.params.n_links, s.replan.interval)
                                      for h in horizons)
        self.replan_duals = {}
        for (_, k_sw), h, intervals in zip(self._schedule, horizons, self.replan_intervals):
            t_sw = k_sw * dt
            path = trajectory.state(t_sw + np.linspace(0.0, h, 50))[:, 0]
            self.replan_duals[k_sw] = reference_duals(
                trajectory, t_sw, intervals, cart_limit=widened_cart_limit(
                    self.cart_limit, path[0], path, self.params.track_half_length))
        self.background = BackgroundWork(dt)
        self._prepare()
        self.reset()

    def with_settings(self, settings: RigSettings) -> RigController:
        """The same controller (reference, design, rig) with other settings, e.g. for ablation.

        Parameters
        ----------
        settings : RigSettings
            The variant's settings (:func:`dataclasses.replace` of :attr:`settings`, or
            :meth:`RigSettings.replaced`).
        """
        return RigController(self.trajectory, self.design, settings, **self._rig)

    # --- construction of trackers ----------------------------------------------------
    def _tracker(self, trajectory, design) -> TVLQRController:
        tracker = TVLQRController(trajectory, design=design, delay_steps=self.tracker_delay)
        s = self.settings
        if s.estimation.filter:
            tracker.estimator = DisturbanceKalmanEstimator(
                design, position_std=np.maximum(self.position_std, 1e-4),
                quantization=self.quantization, accel_std=s.estimation.accel_std,
                disturbance_std=s.estimation.disturbance_std,
                joint_disturbance_std=s.estimation.joint_disturbance_std,
                balance_accel_std=s.balance.accel_std,
                balance_disturbance_std=s.balance.disturbance_std,
                initial_rate_variance=s.estimation.initial_rate_variance,
                initial_disturbance_variance=s.estimation.initial_disturbance_variance,
                initial_joint_accel_variance=s.estimation.initial_joint_accel_variance)
            tracker.reset()
        return tracker

    def _prepare(self):
        """Build what a re-plan uses in this process (the NLPs, the regressor, the compiled
        model and its buffers), so that the first re-plan does not: in the constructor, and
        again where the controller is unpickled (a benchmark's worker process)."""
        dt = self.dt
        model = LumpedDynamics(self.params)
        x = self.trajectory.state(0.0)
        model.rk4(x, np.zeros(2 * _PREDICT_SUBSTEPS + 1), dt / _PREDICT_SUBSTEPS)
        for (_, k_sw), intervals in zip(self._schedule, self.replan_intervals):
            horizon = self.trajectory.tf - k_sw * dt
            replan_problem(self.params, horizon, intervals)
            prepare_replan_design(model, x, horizon, dt)
        momentum_regressor(self.params.n_links, float(self.params.gravity))
        pendulum_scales(self.params)  # the identification's damping unit (cached)


    def reset(self):
        """Start a new episode on the nominal plan."""
        if not hasattr(self, "_nominal_tracker"):
            self._nominal_tracker = self._tracker(self.trajectory, self._nominal_design)
        self._nominal_tracker.reset()
        self._plan = _Plan(self._nominal_tracker, 0, self.trajectory, None, 0.0,
                           self._nominal_actuated)
        self.balance.reset()
        self._d_smooth = 0.0
        self._pending = None
        self._positions, self._states, self._references, self._commands = [], [], [], []
        self._differenced = []  # the observation's states, rates as the driver gives them
        self.events = []
        self.replan_seconds = []
        self.pushes = []
        self._background_seconds = 0.0
        self._pending_job = self._delay_job = None
        self.background.reset()

    # --- protocols -------------------------------------------------------------------
    @property
    def background_lead(self) -> float:
        """Time (s) from an identification to its switch: what a re-plan may take on a rig."""
        return float(self.settings.replan.lead)

    @property
    def delay_residuals(self) -> dict | None:
        """The cart equation's residual RMS (N s) with each delay tried after the catch.

        Keys are delays (periods); None before that identification or without it
        (``balance.delay`` not ``"identified"``).
        """
        return self.balance.residuals

    def diagnostics(self) -> dict:
        """What this episode's re-plans did (strict JSON).

        Returns
        -------
        dict
            ``events`` (list of str), ``replan_seconds`` (list of s),
            ``switch_times`` (s), ``cart_coulomb`` (N, the last identified),
            ``pushes`` (the push each identification took out of its record,
            [force N, start s, end s]; a small one where there was none),
            ``balance_delay`` (periods, the balance's delay now), ``delay_residuals``
            (:attr:`delay_residuals`, keys as strings) and ``disturbance`` (N, the
            filter's last estimate; None without one).
        """
        est = self._plan.tracker.estimator
        residuals = self.delay_residuals
        return {"events": list(self.events), "replan_seconds": list(self.replan_seconds),
                "switch_times": [k_sw * self.dt for _, k_sw in self._schedule],
                "cart_coulomb": self._plan.cart_coulomb, "pushes": [list(p) for p in self.pushes],
                "balance_delay": int(self.balance.delay),
                "delay_residuals": (None if residuals is None else
                                    {str(d): r for d, r in residuals.items()}),
                "disturbance": est.disturbance if est is not None else None}

    # --- the loop --------------------------------------------------------------------
    def _estimated_state(self, plan: _Plan, k_local: int, measured: np.ndarray) -> np.ndarray:
        est = plan.tracker.estimator
        if est is None:
            return measured
        x_ref = plan.reference_state(k_local)
        return x_ref + est.estimate

    def act(self, t, observation) -> float:
        """Cart force (N) to apply now.

        Parameters
        ----------
        t : float
            Time since reset (s).
        observation : ndarray, shape (3N+2,)
            The environment's observation; with the filter its rate entries are
            never read.
        """
        s = self.settings
        k = int(round(float(t) / self.dt))
        self._background_seconds = 0.0
        n = self.params.n_links
        obs = np.array(observation, dtype=float)
        if s.estimation.filter:
            obs[1 + 2 * n:] = 0.0  # the rates a rig's driver differences are not used
        measured = state_from_observation(obs, n)
        self._take_results(k)
        if self._pending is not None and k >= self._pending[0]:
            if k < self.design.steps:
                self._switch(k)
            else:  # ready after t_f: the balance goes on with the plan it has
                self._pending = None
        if self.balance.switch_due(k):
            self.balance.switch_delay(self._plan, k)
            self._delay_job.applied = k
        plan = self._plan
        tracker = plan.tracker
        kl = k - plan.offset
        after_tf = kl >= tracker.design.steps
        if plan.actuated is not None and after_tf:
            u_track = self._balance_act(plan, kl, measured)
        else:
            u_track = tracker.act(kl * self.dt, obs)
        x_hat = self._estimated_state(plan, kl, measured)
        comp = 0.0
        coulomb = self._coulomb(plan)
        if s.friction.compensation and coulomb > 0:
            comp += coulomb * np.tanh(x_hat[n + 1] / s.friction.smoothing)
        if s.balance.friction > 0 and plan.actuated is not None and after_tf:
            comp += self.balance.friction_force()
        if s.estimation.disturbance_compensation:
            d_hat = tracker.estimator.disturbance
            tau = s.balance.compensation_lag
            if tau and after_tf:
                # After t_f, compensate a low-passed estimate: the friction it follows is
                # slow but for its reversals, the encoder noise in d_hat is not.
                self._d_smooth += (d_hat - self._d_smooth) * (1.0 - np.exp(-self.dt / tau))
                d_hat = self._d_smooth
            else:
                self._d_smooth = d_hat
            comp -= d_hat
        limit = tracker.force_limit
        if self._dither.command_amplitude and after_tf:
            comp += self._dither.command(kl - tracker.design.steps)
        u = float(np.clip(u_track + comp, -limit, limit))
        arrives = self.balance.record(k, u, u_track)
        if tracker.estimator is not None:
            if s.balance.filter_lag and after_tf:
                # After t_f the filter is told the force as the lag model has it, at the
                # step it acts, rather than the command at delay + round(lag / dt) steps.
                tracker.estimator.command(kl + self.balance.delay, arrives)
            else:
                k_apply = kl + tracker.delay_steps
                tracker.estimator.command(k_apply,
                                          tracker.estimator.applied(k_apply) + (u - u_track))
        self._positions.append(measured[:n + 1])
        self._states.append(x_hat)
        self._differenced.append(state_from_observation(observation, n))
        self._references.append(plan.reference_state(kl))
        self._commands.append(u)
        for k_id, k_sw in self._schedule:
            if k == k_id:
                self._start("replan", k, k_sw, self._replan)
        if self._delay_schedule is not None and k == self._delay_schedule[0]:
            self._start("delay", k, self._delay_schedule[1], self._identify_delay)
        return u

    def _start(self, name: str, k: int, due: int, work):
        """Start background work on a copy of the record up to step k, for use at step due."""
        record = _Record(k=k, commands=list(self._commands),
                         references=np.array(self._references[:k + 1]),
                         positions=np.array(self._positions[:k + 1]),
                         differenced=np.array(self._differenced[:k + 1]),
                         state=np.array(self._states[k], float), plan=self._plan)
        job = self.background.start(name, k, due, lambda: work(record, due))
        if not self.background.realtime:
            self._background_seconds = job.seconds

    def _take_results(self, k: int):
        """Book the background results handed over at step k."""
        for job, result in self.background.poll(k):
            self.replan_seconds.append(job.seconds)
            if job.name == "delay":
                self.balance.expect_delay(job.due, *result.delay)
                self._delay_job = job
                continue
            self.events.append(result.event)
            if result.push is not None:
                self.pushes.append(result.push)
            if not result.failed:
                self._pending, self._pending_job = (job.due, result.plan), job

    def _coulomb(self, plan: _Plan) -> float:
        """The Coulomb level (N) the friction compensation assumes on this plan."""
        friction = self.settings.friction
        level = friction.level
        if level is None:
            level = plan.cart_coulomb
        elif plan.model is None and not friction.before_replan:
            level = 0.0
        return float(friction.scale * level)

    def _balance_act(self, plan: _Plan, k_local: int, measured: np.ndarray) -> float:
        """The actuated balance regulator's command (N) after t_f, as the tracker would act.

        It replaces the tracker's law (its prediction across a pure delay and the
        plain balance gain) and keeps its bookkeeping: the filter is updated and
        told the command, at the step the tracker's delay convention expects.
        """
        tracker = plan.tracker
        balance = plan.actuated
        error = wrap_angle_error(measured - balance.x_eq, self.params.n_dof)
        est = tracker.estimator
        if est is not None:
            error = est.update(k_local, error)
        u = self.balance.command(balance, error, tracker.force_limit)
        if est is not None and not self.settings.balance.filter_lag:
            est.command(k_local + tracker.delay_steps, u)
        return u

    # --- identification, prediction, re-planning ------------------------------------
    def _recorded_states(self, record: "_Record"):
        """The states identification sees at steps 0..k, shape (k+1, 2(N+1))."""
        if self.settings.replan.smoother == "savgol":
            return smoothed_states(record.positions, self.dt)
        return record.differenced

    def _identify(self, record: "_Record"):
        """(model, cart Coulomb friction N, push) from steps 0..k, or (None, why, None)."""
        dt, k = self.dt, record.k
        states = self._recorded_states(record)
        forces, _ = actuator_forces(record.commands[:k], self.delay_steps, self._model_lag, dt)
        try:
            result = identify_lumped(states, forces, dt, self.params,
                                     instruments=record.references, **self.identification)
            # A fit without a physical realisation (a negative inertia) is rejected alike.
            model = params_from_lumped(result.theta, self.params)
        except ValueError as exc:
            return None, f"identification rejected: {exc}", None
        return model, max(result.cart_coulomb, 0.0), result.pulse

    def _predict(self, dynamics, record: "_Record", k_to):
        """The state at step k_to from the estimate at step k, under the plan tracked then."""
        dt, n, k = self.dt, self.params.n_links, record.k
        plan = record.plan
        x = record.state
        # The lagged force at the start of period k and the commands that reach the cart.
        _, f = actuator_forces(record.commands[:k], self.delay_steps, self._model_lag, dt)
        shadow = TVLQRController(plan.trajectory, design=plan.tracker.design,
                                 delay_steps=self.tracker_delay)
        shadow.take_over(record.commands, k + 1 - plan.offset)
        commands = list(record.commands)
        h = dt / _PREDICT_SUBSTEPS
        stage_times = np.arange(2 * _PREDICT_SUBSTEPS + 1) * (0.5 * h)
        lag = self._model_lag
        for j in range(k, k_to):
            if j > k:
                commands.append(shadow.act((j - plan.offset) * dt, observation_from_state(x, n)))
            c = commands[j - self.delay_steps] if j >= self.delay_steps else 0.0
            # The lagged force at the RK4 stage times 0, h/2, h, ..., dt of the period.
            forces = c if lag == 0 else c + (f - c) * np.exp(-stage_times / lag)
            x = dynamics.rk4(x, np.broadcast_to(forces, stage_times.shape), h)
            f = c if lag == 0 else c + (f - c) * np.exp(-dt / lag)
        return x

    def _replan(self, record: "_Record", k_sw: int) -> "_Replanned":
        """Identify, predict, re-plan and design from a copy of the record (no side effects)."""
        model, friction, push = self._identify(record)
        if model is None:
            return _Replanned(friction)
        dynamics = LumpedDynamics(model)
        x_switch = self._predict(dynamics, record, k_sw)
        plan = record.plan
        # Angles on the branch of the plan being tracked, which the guess continues.
        x_ref = plan.reference_state(k_sw - plan.offset)
        x_switch = x_ref + wrap_angle_error(x_switch - x_ref, self.params.n_dof)
        horizon = self.trajectory.tf - k_sw * self.dt
        t0 = (k_sw - plan.offset) * self.dt

        def guess(t, trajectory=plan.trajectory):
            tt = np.asarray(t, float) + t0
            return trajectory.state(tt), trajectory.control(tt)
        path = plan.trajectory.state(t0 + np.linspace(0.0, horizon, 50))[:, 0]
        cart_limit = widened_cart_limit(self.cart_limit, x_switch[0], path,
                                        self.params.track_half_length)
        try:
            new = replan(x_switch, horizon, model, guess, cart_limit=cart_limit,
                         n_intervals=mesh_intervals(horizon, self.params.n_links,
                                                    self.settings.replan.interval),
                         duals=self.replan_duals.get(k_sw))
        except SolverDidNotConverge as exc:
            return _Replanned(f"re-plan did not converge: {exc}", push)
        design = design_tvlqr(new, dt=self.dt, Q=self.design.Q, R=self.design.R, dynamics=dynamics,
                              substeps=REPLAN_DESIGN_SUBSTEPS, balance_weights=self.balance_weights,
                              compiled_riccati=True)
        return _Replanned("replanned", push,
                          _Plan(self._tracker(new, design), k_sw, new, model, friction,
                                self.balance.regulator(dynamics, design)))

    def _identify_delay(self, record: "_Record", k_switch: int) -> "_DelayFound":
        """The balance's delay from a copy of the record (no side effects)."""
        found = self.balance.delay_candidates(record.plan, self._recorded_states(record),
                                              record.references, record.commands[:record.k],
                                              self.identification)
        return _DelayFound(found)

    def _switch(self, k):
        """Hand over from the current plan to the pending one at step k."""
        _, new = self._pending
        self._pending = None
        old = self._plan
        D = self.tracker_delay
        in_flight = self._commands[len(self._commands) - D:] if D else []
        kl = k - new.offset  # > 0 where the plan was ready after its switch step
        new.tracker.take_over(in_flight, kl)
        old_est, new_est = old.tracker.estimator, new.tracker.estimator
        if new_est is not None:
            z, P = old_est.prior(k - old.offset)
            n = self.params.n_state
            x_prior = old.reference_state(k - old.offset) + z[:n]
            error = wrap_angle_error(x_prior - new.reference_state(kl), self.params.n_dof)
            applied = {kl + j: c - new.feedforward(kl + j) for j, c in enumerate(in_flight)}
            new_est.start(kl, error, z[n:], P, applied)
        self._plan = new
        self._pending_job.applied = k
