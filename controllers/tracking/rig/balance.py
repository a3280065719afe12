"""The rig controller's balance after t_f: designed with the motor, its delay found after the catch.

The plain balance gain, behind a prediction that treats the motor lag as more delay, sees the
lag as a pure delay, which makes a lightly damped fast mode that passes encoder noise on. The
regulator of :func:`controllers.tracking.lqr.actuated_balance_lqr` is designed on the model
with the delay and the lag, its state holding the commands in flight and the lagged force;
:class:`CatchBalance` keeps that state from the commands the trackers send.

A delay two or more periods off the assumed one makes the balance fail; the catch at the top,
whose large and fast forces show the actuator's latency best, is in the record shortly after
t_f, so :meth:`CatchBalance.identify_delay` identifies the whole record with each delay near
the assumed one and, where the cart equation fits best elsewhere, switches the regulator, its
commands in flight and the filter's force queue to that delay.
"""

from __future__ import annotations

import numpy as np

from dip_env.model import ChainDynamics, PendulumParams

from controllers.estimation.identification import identify_lumped_candidates
from controllers.estimation.latency import balance_delay_from_residuals
from controllers.tracking.lqr import ActuatedBalanceLQR, actuated_balance_lqr
from controllers.tracking.rig.actuator import FirstOrderLag, actuator_forces
from controllers.tracking.rig.settings import BalanceSettings

__all__ = ["CatchBalance"]

#: Periods either side of the assumed delay that the delay identification tries.
_DELAY_SEARCH = 3


class CatchBalance:
    """The actuated balance regulators of one controller and their bookkeeping in an episode.

    Parameters
    ----------
    params : PendulumParams
        The nominal pendulum.
    settings : BalanceSettings
        The balance's settings.
    weights : tuple of ndarray or None
        (Q, R) of the regulator; None for the design's.
    dt : float
        Control period (s).
    delay_steps : int
        The delay (periods) the rig is assumed to have, which the swing keeps.
    lag : float
        The modelled motor lag (s).

    Attributes
    ----------
    delay : int
        The delay (periods) the balance's bookkeeping has now: its regulator, the commands in
        flight and the force the filter is told.
    lag_force : float
        The lagged force (N) of the trackers' commands at the start of the next period.
    residuals : dict of int to float or None
        The cart equation's residual RMS (N s) with each delay tried after the catch; None
        before that identification.
    """

    def __init__(self, params: PendulumParams, settings: BalanceSettings, weights, *, dt: float,
                 delay_steps: int, lag: float):
        self.params, self.settings, self.weights = params, settings, weights
        self.dt, self.assumed_delay, self.lag = dt, int(delay_steps), lag
        self._lag = FirstOrderLag(lag, dt)
        # The delay the balance starts with: a fixed one, else the assumed one.
        delay = settings.delay
        self.initial_delay = delay if isinstance(delay, int) else self.assumed_delay
        # The nominal plan's regulators by delay, which serve every episode that keeps it.
        self._nominal = {}
        self.reset()

    def regulator(self, dynamics: ChainDynamics, design, delay: int | None = None
                  ) -> ActuatedBalanceLQR | None:
        """The regulator for a model with a delay (default the first), or None if not asked for.

        ``design`` (a :class:`controllers.tracking.tvlqr.TVLQRResult`) gives the weights
        when the settings have none.
        """
        if not self.settings.actuator:
            return None
        Q, R = self.weights if self.weights is not None else (design.Q, design.R)
        delay = self.initial_delay if delay is None else int(delay)
        return actuated_balance_lqr(dynamics, Q, R, self.dt, delay_steps=delay, lag=self.lag,
                                    command_rate=self.settings.command_rate)

    def nominal_regulator(self, design, delay: int | None = None) -> ActuatedBalanceLQR | None:
        """:meth:`regulator` on the nominal model, built once per delay."""
        delay = self.initial_delay if delay is None else int(delay)
        if delay not in self._nominal:
            self._nominal[delay] = self.regulator(ChainDynamics(self.params), design, delay)
        return self._nominal[delay]

    def reset(self):
        """Forget the episode: no command sent, the first delay, no identification."""
        # The trackers' own commands (without compensation), and each command's mean force on
        # the cart over the period it reaches, whatever the delay.
        self._track_commands, self._arrivals = [], []
        self.lag_force = 0.0
        self._f_ahead = 0.0
        self.delay = self.initial_delay
        self.residuals = None
        self._pending = None
        self._arrival_rate = 0.0

    def record(self, k: int, u: float, u_track: float) -> float:
        """Book the command u (N) sent at step k, u_track (N) of it the tracker's.

        Returns
        -------
        float
            The mean force (N) of u on the cart over the period it reaches, ``delay`` periods
            on, through the modelled lag.
        """
        arrives, self._f_ahead = self._lag.step(self._f_ahead, u)
        self._track_commands.append(u_track)
        self._arrivals.append(arrives)
        if self.lag > 0:
            D = self.delay
            arriving = self._track_commands[k - D] if k >= D else 0.0
            self.lag_force = self._lag.end(self.lag_force, arriving)
        return arrives

    def command(self, regulator: ActuatedBalanceLQR, error, force_limit: float) -> float:
        """The regulator's command (N) for the estimated error from its equilibrium.

        Parameters
        ----------
        regulator : ActuatedBalanceLQR
            The plan's regulator.
        error : ndarray, shape (2(N+1),)
            The state's error from the upright (m, rad, m/s, rad/s).
        force_limit : float
            ``|u|`` bound (N).
        """
        D = self.delay
        commands = self._track_commands
        in_flight = ([0.0] * D + commands)[len(commands):] if D else []
        previous = commands[-1] if commands else 0.0
        u = float(np.clip(regulator.command(error, self.lag_force, in_flight, previous),
                          -force_limit, force_limit))
        if self.settings.friction > 0:
            # The cart's rate when this command has arrived and risen through the lag:
            # friction compensation must have the sign friction will have then.
            z = np.concatenate([error, [self.lag_force][:regulator.n_lag], in_flight,
                                [previous][:int(regulator.memory)]])
            for _ in range(D + int(round(self.lag / self.dt))):
                z = regulator.Ad @ z + regulator.Bd[:, 0] * u
            self._arrival_rate = float(z[self.params.n_dof])
        return u

    def friction_force(self) -> float:
        """The friction feedforward (N) for the cart's rate at the last command's arrival."""
        s = self.settings
        return s.friction * np.tanh(self._arrival_rate / s.friction_smoothing)

    def identify_delay(self, plan, k_switch: int, states, instruments, commands,
                       identification: dict):
        """Pick the balance's delay from the record, to take effect at step ``k_switch``:
        :meth:`delay_candidates`, then :meth:`expect_delay` (parameters as theirs)."""
        self.expect_delay(k_switch, *self.delay_candidates(plan, states, instruments, commands,
                                                          identification))

    def delay_candidates(self, plan, states, instruments, commands, identification: dict):
        """The balance's delay from the record, and its regulator; no state changes.

        Each candidate, the assumed delay and up to ``_DELAY_SEARCH`` periods either side, is
        identified on the whole record with the modelled lag, and
        :func:`controllers.estimation.latency.balance_delay_from_residuals` decides from the
        cart row's residuals. What it measures is the actuator's latency as a whole: a lag
        longer than the assumed one shows as a longer delay.

        Parameters
        ----------
        plan : object
            The plan the controller tracks: its ``model`` (None for the nominal one) and its
            ``tracker``.
        states, instruments : ndarray, shape (k+1, 2(N+1))
            The states identification sees and the references, steps 0..k.
        commands : sequence of float, length k
            The commands (N) sent at steps 0..k-1.
        identification : dict
            Keyword arguments of :func:`controllers.estimation.identification.identify_lumped`.

        Returns
        -------
        tuple
            ``(residuals, delay, regulator)``: the residual RMS (N s) by delay tried (empty
            if no candidate could be identified), the delay chosen (periods) and its
            regulator, both None if none was.
        """
        D = self.assumed_delay
        delays = range(max(0, D - _DELAY_SEARCH), D + _DELAY_SEARCH + 1)
        forces = np.array([actuator_forces(commands, d, self.lag, self.dt)[0] for d in delays])
        try:
            # One record of states for every candidate: its regressors are built once.
            results = identify_lumped_candidates(states, forces, self.dt, self.params,
                                                 instruments=instruments, **identification)
        except ValueError:
            return {}, None, None
        residuals = {d: float(r.residual_rms[0]) for d, r in zip(delays, results)}
        best = balance_delay_from_residuals(residuals, D, mismatch=self.settings.delay_mismatch)
        if best is None:
            return residuals, None, None
        if plan.model is not None:
            actuated = self.regulator(ChainDynamics(plan.model), plan.tracker.design, best)
        else:
            actuated = self.nominal_regulator(plan.tracker.design, best)
        return residuals, best, actuated

    def expect_delay(self, k_switch: int, residuals: dict, delay, regulator):
        """Book what :meth:`delay_candidates` found; a chosen delay takes effect from step
        ``k_switch`` on (:meth:`switch_due`)."""
        self.residuals = residuals
        if delay is not None:
            self._pending = (k_switch, delay, regulator)

    def switch_due(self, k: int) -> bool:
        """Whether a delay identified earlier takes effect at step k (its step or, when it was
        ready late, the first step after)."""
        return self._pending is not None and k >= self._pending[0]

    def switch_delay(self, plan, k: int):
        """From step k on, balance ``plan`` with the identified delay and its regulator.

        Nothing changes before the plan's t_f or without a regulator of the actuator. The
        lagged force is recomputed, and the filter told the forces in flight, as the new delay
        has them.
        """
        _, delay, actuated = self._pending
        self._pending = None
        kl = k - plan.offset
        if plan.actuated is None or kl < plan.tracker.design.steps:
            return
        plan.actuated = actuated
        self.delay = delay
        if self.lag > 0:
            _, self.lag_force = actuator_forces(self._track_commands, delay, self.lag, self.dt)
        est = plan.tracker.estimator
        if est is not None and self.settings.filter_lag:
            est.forget_commands(kl)
            for j in range(kl, kl + delay):
                c = j + plan.offset - delay
                est.command(j, self._arrivals[c] if c >= 0 else 0.0)
