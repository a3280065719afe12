"""A swing-up controller for a rig: encoders only, model error, friction, lag, delay and pushes.

On a rig the driver reports encoder counts; the rates it offers are backward
differences of quantised, noisy positions (0.6 rad/s of quantisation noise for a
2048-count encoder at 5 ms). :class:`RigController` never reads them. It builds
on the adaptive controller (:mod:`controllers.tracking.adaptive`) and changes what it is fed
and what it plans with:

1. **Estimation.** Feedback uses the estimate of a Kalman filter on the
   encoder positions (:class:`DisturbanceKalmanEstimator`), on the tracking
   error along the reference plus one more state, a force disturbance on the cart
   (friction left uncompensated, model error in the cart channel, pushes). The
   estimated disturbance is subtracted from the force: a disturbance observer.
2. **Identification from a smoother.** Identification is offline on a window, so
   it can look ahead: the recorded encoder positions are smoothed and
   differentiated by a centred Savitzky-Golay filter (:func:`smoothed_states`)
   before :func:`controllers.estimation.identification.identify_lumped`, which also fits one
   push on the cart of unknown force and start (``push_duration``).
3. **The actuator in the model.** The forces that identification and prediction
   use are the commands delayed by the delay and passed through the motor's
   first-order lag (:func:`actuator_forces`); the trackers treat the lag as
   ``round(lag / dt)`` more periods of delay, which their delay compensation
   predicts across.
4. **Re-planning.** At each time of ``identify_at`` (by default once, at 0.5 s;
   ``tvlqr-rig`` for the DIP twice, :data:`RIG_IDENTIFY_AT`) the model is
   identified on everything measured so far, the state ``lead`` ahead predicted,
   and the remainder re-planned (cart within ``cart_limit``) and tracked by a new
   TVLQR.
5. **A balance designed with the motor** (:data:`RIG_BALANCE`, for N = 2). After
   t_f the regulator is :func:`controllers.tracking.lqr.actuated_balance_lqr`, designed on
   the model with the assumed delay and lag, with the link rates weighted; the
   filter is told the lagged force each command puts on the cart and trusts the
   upright linearisation more.
6. **Dither against joint friction** (:data:`RIG_BALANCE`, for N = 2). After t_f a
   50 Hz square wave, as strong on the cart as 8 N applied directly, keeps the
   unactuated joints slipping, which ends the limit cycle their Coulomb friction
   holds the balance in.

7. **The delay identified after the catch** (``balance_delay="identified"``, for N = 2).
   At t_f + 0.25 s the whole record is identified once for each delay within three
   periods of the assumed one; where the cart equation fits best
   (:func:`identified_latency`) is shorter, or two or more periods longer, the balance
   regulator, its commands in flight and the filter's force queue switch to it (a
   period short of it if longer; :func:`balance_delay_from_residuals`) ``lead`` later.

Every lever is a constructor argument, so ``benchmarks/ablate_rig.py`` can
switch them off one at a time.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.signal import savgol_filter

from dip_env.model import ChainDynamics, params_from_lumped, wrap_angle, wrap_angle_error
from dip_env.observation import observation_from_state, state_from_observation

from controllers.errors import SolverDidNotConverge
from controllers.estimation.kalman import encoder_noise
from controllers.estimation.identification import identify_lumped, momentum_regressor
from controllers.optimal.replan import replan, replan_problem
from controllers.optimal.trajectory import Trajectory
from controllers.tracking.lqr import actuated_balance_lqr
from controllers.tracking.tvlqr import (DEFAULT_EXCURSIONS, TVLQRController, TVLQRResult, bryson_weights,
                    design_tvlqr, with_balance)

__all__ = ["smoothed_states", "actuator_forces", "dither_command", "DisturbanceKalmanEstimator",
           "RigController", "with_balance", "IDENTIFY_AT", "LEAD", "PUSH_DURATION",
           "RIG_IDENTIFY_AT", "rig_identify_at", "RIG_BALANCE", "rig_balance_settings",
           "BALANCE_DELAY_AFTER", "BALANCE_DELAY_MISMATCH",
           "identified_latency", "balance_delay_from_residuals"]

#: Default times (s) of the identifications and re-plans. One, at 0.5 s: with the plain
#: balance (before :data:`RIG_BALANCE`) a second at 1.0 s (switching at 1.25 s, in the fastest
#: part of the swing) lost trials on 25 + 25 tuning trials (run seeds 1000, 2000) of ``lab``
#: (48 against 50 of 50) and of ``harsh`` (9 against 22 of 50); see ``benchmarks/ablate_rig.py``.
IDENTIFY_AT = (0.5,)

#: The identification times (s) of ``tvlqr-rig`` by number of links, where tuned (the DIP's;
#: any other N keeps :data:`IDENTIFY_AT`). With the balance of :data:`RIG_BALANCE` a second
#: re-plan pays: on tuning trials (run seeds 1000 + 3000 and 2000,
#: 400 trials) ``harsh`` went from 329 to 364, 359 and 351 successes with it at 1.0, 1.1 and
#: 1.2 s, ``lab`` kept 549-550 of 550 (seeds 3000, 4000) and ``realistic`` and ``hard`` went
#: from 98 to 100 of 100 (seed 1000). 1.0 s lost ``lab`` trials with the push at 0.6-1.2 s (198
#: of 200, seed 1000; 200 at 1.1 s) and raised its residual from 0.0036 to 0.0045 rad.
#: README, ``tvlqr-rig``, change 9.
RIG_IDENTIFY_AT = {2: (0.5, 1.1)}

#: Default duration (s) of the push identification looks for in its record: that of the
#: ``lab`` and ``harsh`` families' pushes. On 200 tuning trials of ``lab`` with the push in
#: the record (run seed 1000) it took the successes from 178 to 200, and with a 100 ms push
#: from 82 to 100 of 100 (seed 5000); README, ``tvlqr-rig``, change 8.
PUSH_DURATION = 0.05

#: Default time (s) after t_f of the identification that picks the balance's delay
#: (``balance_delay="identified"``): the catch at the top, whose large and fast forces show
#: the actuator's latency best, is in the record.
BALANCE_DELAY_AFTER = 0.25

#: How many periods longer than the assumed delay the identified one must be for the balance
#: to lengthen its delay (:func:`balance_delay_from_residuals`; a shorter one is always taken).
BALANCE_DELAY_MISMATCH = 2

#: Default time (s) from an identification to its switch. Identification, prediction,
#: re-plan and design took 0.13-0.20 s on this 2-core machine at a load of 12 with one
#: BLAS thread (0.25-0.33 s with several, which contend); 0.25 s leaves a margin. On 40
#: tuning trials of ``lab`` (seed 1000) leads of 0.15, 0.2 and 0.25 s all succeed in 40.
LEAD = 0.25

#: The balance after t_f of ``tvlqr-rig`` by number of links, where it was tuned (the DIP's;
#: any other N keeps the plain balance of the design). On ``harsh`` the plain balance is held
#: in a cart-friction limit cycle at 1-3 Hz, and it passes encoder noise on at 12-100 Hz
#: through a 77 Hz mode (damping 0.17) that its pure-delay view of the motor lag makes.
#: Tuned on run seeds 1000 and 2000 of ``harsh`` (48 trials), ``lab`` (48, then 150 a seed)
#: and a family between them (README, ``tvlqr-rig``): the regulator designed with the delay
#: and the lag, and the filter told of the lag after t_f (without it ``lab`` lost 13 of 48);
#: the link rates weighted (0.4 rad/s instead of 18); a quieter filter after t_f (5 instead
#: of 30 m/s^2, rad/s^2), which the upright linearisation allows. A cheaper force (3.5 N)
#: held ``harsh`` better (34 of 48 against 28) but lost 8 of the 500 ``lab`` benchmark trials
#: to rate noise (2 of 150 tuning trials); with the design's 2.2 N none of 150 failed.
#: A 50 Hz dither after t_f (``balance_dither``, 8 N: it moves the cart as an 8 N square wave
#: would) ends the joint-friction limit cycle. On tuning trials (run seeds 1000 + 2000, 24 each,
#: unless marked) it took ``harsh`` from 26 to 35 of 48 (seed 3000: 29 to 36 of 48) and its
#: median residual from 0.034 to 0.023 rad, ``lab`` from 0.0079 to 0.0036 rad (150 of 150 either
#: way, seed 1000), and kept ``realistic`` and ``hard`` at 200 of 200 (seed 1000); 6 and 10 N
#: gave 36 and 38 of 48 on ``harsh``, 10 N lost one ``hard`` trial of 200. Sized as a peak at
#: the cart instead (16 N), the lag-free ``realistic`` got twice the dither and lost 4 of its
#: 200 benchmark trials to the link rates it adds.
#: The link rates weighted apart (``e_thd`` 0.25 rad/s on link 1, 0.7 on link 2, instead of 0.4
#: on both): what fails ``harsh`` is link 1's rate running over the 1 rad/s bound while the angles
#: stay well inside theirs. On tuning trials ``harsh`` went from 139 to 154 of 240 (run seeds
#: 1000 + 2000, 3000, 4000 + 5000), ``lab`` stayed at 150 and 148 of 150 (seeds 1000, 2000)
#: and 496 of 500 (3000 + 4000), ``realistic`` and ``hard`` at 100 of 100; (0.2, 1.0) gave
#: ``harsh`` 45 of the first 48 but lost ``lab`` trials (149 of 150) and 5 of 48 in a middle
#: family, and (0.3, 1.0) helped less. README, ``tvlqr-rig``, changes 6 and 7.
#: With the second re-plan and the push fit (changes 8, 9) a stronger dither paid: 10 N took
#: ``harsh`` from 358 to 369 of 400 (run seeds 1000-4000), 9, 12 and 14 N gave 182, 178 and
#: 151 of 200; ``lab``, ``realistic`` kept 199 and 200 of 200, ``hard`` 199 (200 at 8 N).
#: The balance's delay identified after the catch (``balance_delay="identified"``): with a
#: delay two or more periods off the assumed one the balance fails (``lab`` with 0-20 ms of
#: delay, assumed 10: 31 of 50, run seed 11); with it, 46 of 50; a middle family 41 -> 46 of
#: 50, ``harsh`` with 0-20 ms 35 -> 44 of 50; ``harsh`` 369 -> 378 of 400 (seeds 1000-4000),
#: ``lab``, ``realistic``, ``hard`` (1000 + 2000) unchanged at 199, 200, 199 of 200.
#: README, ``tvlqr-rig``, change 10.
RIG_BALANCE = {2: {"balance_actuator": True, "balance_filter_lag": True,
                   "balance_excursions": {**DEFAULT_EXCURSIONS, "e_thd": (0.25, 0.7)},
                   "balance_accel_std": 5.0, "balance_dither": 10.0,
                   "balance_delay": "identified"}}


def rig_identify_at(n_links: int, tf: float, dt: float, lead: float = LEAD) -> tuple:
    """The identification times (s) of ``tvlqr-rig`` for N links that fit a swing of t_f (s).

    Those of :data:`RIG_IDENTIFY_AT` (or :data:`IDENTIFY_AT`) whose switch, ``lead``
    later, comes more than 10 control periods of ``dt`` (s) before t_f.
    """
    times = RIG_IDENTIFY_AT.get(int(n_links), IDENTIFY_AT)
    return tuple(t for t in times if t + lead < tf - 10 * dt) or times[:1]


def rig_balance_settings(n_links: int) -> dict:
    """The :class:`RigController` balance settings of ``tvlqr-rig`` for N links (a fresh dict)."""
    return {k: (dict(v) if isinstance(v, dict) else v)
            for k, v in RIG_BALANCE.get(int(n_links), {}).items()}


#: RK4 steps per control period of the re-planned TVLQR's linearisation and of the
#: prediction: enough at 5 ms (1.25 and 2.5 ms steps), and they keep the mid-swing
#: computation inside its lead.
_DESIGN_SUBSTEPS = 4

#: Periods either side of the assumed delay that the balance's delay identification tries.
_DELAY_SEARCH = 3
_PREDICT_SUBSTEPS = 2


def smoothed_states(positions, dt: float, *, window: int = 9, order: int = 2) -> np.ndarray:
    """States from sampled encoder positions by a centred Savitzky-Golay filter.

    Parameters
    ----------
    positions : ndarray, shape (m, N+1)
        Cart position (m) and absolute angles (rad) at the sample times k dt; the
        angles may be wrapped (they are unwrapped first).
    dt : float
        Sample period (s).
    window : int
        Samples in the filter's window, odd and > ``order``. The fit is centred, so
        unlike a backward difference it has no lag; it needs the samples after each
        point, which an offline identification has.
    order : int
        Degree of the local polynomial.

    Returns
    -------
    ndarray, shape (m, 2(N+1))
        [x, th_1..th_N, x', th_1'..th_N'] smoothed, angles unwrapped (rad), rates
        in m/s and rad/s.

    Raises
    ------
    ValueError
        For a bad shape, non-finite samples, or a window that does not fit.
    """
    positions = np.array(positions, dtype=float)
    if positions.ndim != 2 or positions.shape[1] < 2:
        raise ValueError(f"positions must have shape (m, N+1) with N >= 1, got {positions.shape}")
    if not np.all(np.isfinite(positions)):
        raise ValueError("positions must be finite")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt}")
    window, order = int(window), int(order)
    if window % 2 == 0 or window <= order or order < 1:
        raise ValueError(f"window must be odd and larger than order >= 1, got {window} and {order}")
    if positions.shape[0] < window:
        raise ValueError(f"{positions.shape[0]} samples are fewer than the window of {window}")
    positions[:, 1:] = np.unwrap(positions[:, 1:], axis=0)
    smooth = savgol_filter(positions, window, order, axis=0, mode="interp")
    rates = savgol_filter(positions, window, order, deriv=1, delta=dt, axis=0, mode="interp")
    return np.hstack([smooth, rates])


def actuator_forces(commands, delay_steps: int, lag: float, dt: float, *, initial: float = 0.0):
    """Mean force on the cart over each period, for commands held over the periods.

    The actuator applies command k at period k + ``delay_steps`` (zero before) through a
    first-order lag f' = (c - f) / lag.

    Parameters
    ----------
    commands : array_like, shape (m,)
        Commanded forces (N), one per control period.
    delay_steps : int
        Delay in periods.
    lag : float
        Time constant (s); 0 for none.
    dt : float
        Period (s).
    initial : float
        Lagged force at the start (N).

    Returns
    -------
    mean : ndarray, shape (m,)
        Mean force over each period (N), what the sampled equations of motion need.
    final : float
        The lagged force at the end of the last period (N).
    """
    commands = np.asarray(commands, float).reshape(-1)
    if int(delay_steps) != delay_steps or delay_steps < 0:
        raise ValueError(f"delay_steps must be a non-negative integer, got {delay_steps!r}")
    if not (np.isfinite(lag) and lag >= 0):
        raise ValueError(f"lag must be a non-negative time (s), got {lag}")
    m = commands.size
    held = np.concatenate([np.zeros(min(m, int(delay_steps))), commands])[:m]
    if lag == 0:
        return held, (float(held[-1]) if held.size else float(initial))
    a = np.exp(-dt / lag)
    # Mean of c + (f0 - c) exp(-s / lag) over one period.
    w = lag / dt * (1.0 - a)
    mean = np.empty_like(held)
    f = float(initial)
    for k, c in enumerate(held):
        mean[k] = c + (f - c) * w
        f = c + (f - c) * a
    return mean, f


def dither_command(amplitude: float, half_period: float, lag: float) -> float:
    """Command (N) of a square wave that, through a first-order lag, moves the cart as much
    as a square wave of ``amplitude`` applied directly.

    What keeps a joint slipping is the rate the dither gives it, and a rate swing is the
    area of one lobe of the force. In steady state a command square of +-c through the lag
    f' = (c - f) / lag swings between +-c T, T = tanh(h / (2 lag)); each lobe (between two
    zero crossings) has the area c (h - 2 lag ln(1 + T) - lag + lag (1 + T) exp(-h / lag)
    + lag T), against c h without the lag.

    Parameters
    ----------
    amplitude : float
        Amplitude (N) of the equivalent square wave on the cart.
    half_period : float
        h (s).
    lag : float
        Time constant (s) of the lag; 0 for none.

    Returns
    -------
    float
        The command's amplitude c (N).
    """
    if lag == 0:
        return float(amplitude)
    h, T = half_period, np.tanh(half_period / (2 * lag))
    lobe = (h - 2 * lag * np.log1p(T) - lag + lag * (1 + T) * np.exp(-h / lag) + lag * T)
    return float(amplitude) * h / lobe


class DisturbanceKalmanEstimator:
    """Kalman filter for the tracking error and the disturbances, from encoders only.

    The state is z = [e, d, a]: e = x - x_ref (shape (2(N+1),)); d (N), a force on
    the cart that the model does not have (friction left uncompensated, model error
    in the cart channel, pushes); and a (shape (N,), rad/s^2), angular accelerations
    of the links that the model does not have (joint friction, model error). d and a
    are random walks. Along the reference

        e_{k+1} = Ad[k] e_k + Bd[k] (du_k + d_k) + G a_k,

    with G the effect of an acceleration held over one period (dt^2/2 on the angle,
    dt on its rate), and the measurement y_k = C e_k + v_k of the N+1 positions. It
    extends :class:`controllers.estimation.kalman.PositionKalmanEstimator` by d and a, with
    the same interface (:class:`controllers.estimation.kalman.Estimator`). With a, the
    filter can trust the model more (a small ``accel_std``, so less encoder noise
    in the rates) and still not be biased by a slowly wrong model.

    Parameters
    ----------
    design : controllers.tracking.tvlqr.TVLQRResult
        Supplies Ad[k], Bd[k] along the reference and the balance linearisation.
    position_std : float or array_like, shape (N+1,)
        Encoder noise standard deviation (m, rad).
    quantization : float or array_like, shape (N+1,)
        Encoder resolution (m, rad); adds q^2/12 to the measurement variance.
    accel_std : float or array_like, shape (N+1,)
        Standard deviation (m/s^2, rad/s^2) of the unmodelled accelerations that
        are white over one period.
    disturbance_std : float
        Random-walk intensity of d (N / sqrt(s)): how fast the filter lets the
        cart disturbance change.
    joint_disturbance_std : float
        Random-walk intensity of a (rad/s^2 / sqrt(s)); 0 leaves a out.
    balance_accel_std : float or array_like, shape (N+1,), optional
        ``accel_std`` after t_f (m/s^2, rad/s^2), on the upright linearisation,
        which is far more accurate than the swing's; default ``accel_std``. A
        smaller value passes less encoder noise into the rates.
    balance_disturbance_std : float, optional
        ``disturbance_std`` after t_f (N / sqrt(s)); default ``disturbance_std``.
    """

    def __init__(self, design: TVLQRResult, *, position_std=1e-3, quantization=0.0,
                 accel_std=30.0, disturbance_std=100.0, joint_disturbance_std=0.0,
                 balance_accel_std=None, balance_disturbance_std=None):
        self.design = design
        n = design.x_ref.shape[1]
        nq = n // 2
        pos_var, accel = encoder_noise(position_std, quantization, accel_std, nq)
        for name, value in (("disturbance_std", disturbance_std),
                            ("joint_disturbance_std", joint_disturbance_std)):
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be non-negative and finite, got {value}")
        n_joint = nq - 1 if joint_disturbance_std > 0 else 0
        m = n + 1 + n_joint
        self._n, self._nq, self._m = n, nq, m
        dt = design.dt
        G = np.vstack([0.5 * dt ** 2 * np.eye(nq), dt * np.eye(nq)])
        self._G_joint = G[:, 1:1 + n_joint]
        W = np.zeros((m, m))
        W[:n, :n] = G @ np.diag(accel ** 2) @ G.T
        W[n, n] = disturbance_std ** 2 * dt
        W[n + 1:, n + 1:] = np.eye(n_joint) * joint_disturbance_std ** 2 * dt
        self._W = W
        # The process noise after t_f, where the model is the upright linearisation.
        W_bal = W.copy()
        if balance_accel_std is not None:
            _, accel_bal = encoder_noise(position_std, quantization, balance_accel_std, nq)
            W_bal[:n, :n] = G @ np.diag(accel_bal ** 2) @ G.T
        if balance_disturbance_std is not None:
            if not (np.isfinite(balance_disturbance_std) and balance_disturbance_std >= 0):
                raise ValueError(f"balance_disturbance_std must be non-negative and finite, "
                                 f"got {balance_disturbance_std}")
            W_bal[n, n] = balance_disturbance_std ** 2 * dt
        self._W_balance = W_bal
        self._V = np.diag(pos_var)
        self._C = np.hstack([np.eye(nq), np.zeros((nq, m - nq))])
        # The disturbances are unknown at the start: a few newtons, a few rad/s^2.
        self._P0 = np.diag(np.concatenate([pos_var, np.full(nq, 1e-2), [4.0],
                                           np.full(n_joint, 4.0)]))
        self._F_cache = {}
        self.reset()

    def reset(self):
        """Start from zero error and disturbance with the prior covariance."""
        self._z = np.zeros(self._m)
        self._P = self._P0.copy()
        self._last_k = None
        self._applied = {}

    def start(self, k: int, error, disturbance: float, covariance, applied: dict):
        """Continue from another filter's prior at step k (before its correction there).

        Parameters
        ----------
        k : int
            This filter's step index of the next :meth:`update`.
        error : ndarray, shape (2(N+1),)
            Prior estimate of x - x_ref at step k for this filter's reference.
        disturbance : ndarray, shape (m - 2(N+1),)
            Prior estimate of the disturbances [d, a] (N, rad/s^2).
        covariance : ndarray, shape (m, m)
            Prior covariance of [e, d, a].
        applied : dict of int to float
            Force deviations (N) from this reference's feedforward that will act at
            steps >= k (the commands in flight).
        """
        self._z = np.concatenate([np.asarray(error, float), np.atleast_1d(disturbance)])
        self._P = np.array(covariance, float)
        self._last_k = int(k)
        self._applied = {int(j): float(v) for j, v in applied.items()}

    @property
    def estimate(self) -> np.ndarray:
        """The current estimate of the tracking error e, shape (2(N+1),)."""
        return self._z[:self._n].copy()

    @property
    def disturbance(self) -> float:
        """The current estimate of the cart force disturbance d (N)."""
        return float(self._z[self._n])

    def command(self, k, du):
        """Record the force deviation du (N) that will act during step k (a later call wins)."""
        self._applied[int(k)] = float(du)

    def forget_commands(self, k):
        """Drop the force deviations recorded for steps >= k."""
        self._applied = {j: v for j, v in self._applied.items() if j < int(k)}

    def applied(self, k) -> float:
        """The force deviation (N) recorded for step k (0 if none)."""
        return self._applied.get(int(k), 0.0)

    def _transition(self, k):
        d = self.design
        if k < d.steps:
            Ad, Bd = d.Ad[k], d.Bd[k, :, 0]
        else:
            key = "balance"
            if key in self._F_cache:
                return self._F_cache[key]
            Ad, Bd = d.balance.Ad, d.balance.Bd[:, 0]
        n = self._n
        F = np.eye(self._m)
        F[:n, :n], F[:n, n] = Ad, Bd
        F[:n, n + 1:] = self._G_joint
        out = (F, Bd)
        if k >= d.steps:
            self._F_cache["balance"] = out
        return out

    def prior(self, k):
        """The prediction to step k without correcting (mean, covariance); state unchanged."""
        z, P = self._z.copy(), self._P.copy()
        if self._last_k is not None:
            for j in range(self._last_k, k):
                F, Bd = self._transition(j)
                z = F @ z
                z[:self._n] += Bd * self._applied.get(j, 0.0)
                P = F @ P @ F.T + (self._W if j < self.design.steps else self._W_balance)
        return z, P

    def update(self, k, measured_error):
        """Predict to step k and correct with the measured positions.

        Parameters
        ----------
        k : int
            Control step index.
        measured_error : ndarray, shape (2(N+1),)
            Measured state minus reference; only the N+1 positions are used.

        Returns
        -------
        ndarray, shape (2(N+1),)
            The estimate of the error at step k.
        """
        z, P = self.prior(k)
        for j in [j for j in self._applied if j < k]:
            del self._applied[j]
        self._last_k = int(k)
        C = self._C
        innovation = np.asarray(measured_error, float)[:self._nq] - C @ z
        innovation[1:] = wrap_angle(innovation[1:])
        S = C @ P @ C.T + self._V
        gain = np.linalg.solve(S, C @ P).T
        z = z + gain @ innovation
        I_KC = np.eye(self._m) - gain @ C
        self._P = I_KC @ P @ I_KC.T + gain @ self._V @ gain.T
        self._z = z
        return z[:self._n].copy()


def identified_latency(residuals: dict) -> float:
    """The delay (periods, fractional) at the minimum of the cart row's residual.

    Parameters
    ----------
    residuals : dict of int to float
        The cart equation's residual RMS (N s) identified with each whole delay.

    Returns
    -------
    float
        The vertex of the parabola through the smallest residual and its two
        neighbours; the smallest residual's delay where a neighbour is missing.
    """
    best = min(residuals, key=residuals.get)
    if best - 1 not in residuals or best + 1 not in residuals:
        return float(best)
    r0, r1, r2 = residuals[best - 1], residuals[best], residuals[best + 1]
    curvature = r0 - 2 * r1 + r2
    return float(best + 0.5 * (r0 - r2) / curvature) if curvature > 0 else float(best)


def balance_delay_from_residuals(residuals: dict, assumed: int) -> int | None:
    """The whole delay (periods) to balance with, or None to keep the assumed one.

    The identified delay (:func:`identified_latency`, rounded) when it is shorter
    than the assumed one; when it is at least :data:`BALANCE_DELAY_MISMATCH` periods
    longer, one period less than it; None otherwise, or when the smallest residual
    is at the longest delay tried (the fit still improves there, so something other
    than the delay is wrong with it). The balance tolerates a delay assumed a period
    short far better than a period long, and the identification reads a lag longer
    than the assumed one as more delay: so it shortens freely and lengthens only for
    a gross mismatch, and then not all the way.
    """
    best = min(residuals, key=residuals.get)
    if best == max(residuals):
        return None
    delay = max(0, int(round(identified_latency(residuals))))
    if delay >= int(assumed) + BALANCE_DELAY_MISMATCH:
        return delay - 1
    return delay if delay < int(assumed) else None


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


class RigController:
    """Encoder-only TVLQR that identifies the pendulum and re-plans, with a disturbance observer.

    Parameters
    ----------
    trajectory : controllers.optimal.trajectory.Trajectory
        The nominal optimal swing-up.
    design : controllers.tracking.tvlqr.TVLQRResult
        TVLQR along it (its dt is the control period).
    delay_steps : int
        Assumed actuation delay in control periods.
    force_lag : float
        Assumed time constant (s) of the motor's first-order lag.
    position_std, quantization : array_like, shape (N+1,)
        Assumed encoder noise and resolution (m, rad), for the filters.
    identify_at : sequence of float
        Times (s) of the identifications; each re-plan switches ``lead`` later,
        before the next identification.
    lead : float
        Time (s) from an identification to its switch: what the computation may take.
    estimator : bool
        Feedback from the Kalman filter (True) or from the observation's rates,
        i.e. the driver's differenced encoder readings (False).
    disturbance_compensation : bool
        Subtract the filter's estimate of the cart force disturbance (needs ``estimator``).
    disturbance_std : float
        Random-walk intensity of the cart disturbance (N / sqrt(s)). On the tuning
        trials 30 leaves a friction limit cycle (``lab`` residual 0.012 rad, ``harsh``
        5 of 30) and 300 passes encoder noise on to the force (``lab`` 25 of 30);
        100 gives 30 of 30 and 0.005 rad, and 14 of 30 on ``harsh``.
    joint_disturbance_std : float
        Random-walk intensity of the links' unmodelled accelerations (rad/s^2 /
        sqrt(s)); 0 (the default) leaves them out of the filter. With them the filter
        could trust the model more (a smaller ``accel_std``), but on 24 tuning trials
        of ``harsh`` (20, 10), (50, 10) and (50, 5) gave 6, 7 and 3 successes.
    accel_std : float
        The filter's unmodelled accelerations (m/s^2, rad/s^2).
    smoother : {"savgol", "difference"}
        What identification sees: Savitzky-Golay states from the encoder record,
        or the observation's differenced rates.
    lag_model : bool
        Whether identification, prediction and trackers know the motor lag.
    friction_compensation : bool
        Add the identified cart Coulomb friction F_c tanh(x' / v_s) after a re-plan,
        with x' from the filter (or the observation without one). Off by default:
        with the disturbance observer it over-compensates (the identified F_c runs
        above the true one) and drives a limit cycle; on the tuning trials it took
        ``harsh`` from 14 to 0 of 30 and the ``lab`` residual from 0.005 to 0.018 rad.
    friction_smoothing : float
        v_s (m/s).
    friction_scale : float
        The fraction of the Coulomb level that is compensated (under-compensation
        leaves the observer a remainder of one sign rather than an overshoot).
    friction_level : float, optional
        The Coulomb level (N) to compensate, e.g. the nominal one of the rig's
        family; default the one identified at the re-plan.
    friction_before_replan : bool
        With ``friction_level``, compensate from the start, not only after the re-plan.
    cart_limit : float, optional
        |x| bound (m) of the re-planned cart path; default 0.8 of the track.
    Q, R : optional
        Weights of the re-planned TVLQRs (default those of ``design``).
    balance_excursions : dict, optional
        Bryson excursions (:func:`controllers.tracking.tvlqr.bryson_weights` keywords) of
        another balance regulator after t_f; default that of ``design``.
    identification : dict, optional
        Keyword arguments of :func:`controllers.estimation.identification.identify_lumped`.
    push_duration : float, optional
        Identification also fits one push on the cart of this duration (s), of
        unknown force and start (``pulse_duration`` of
        :func:`controllers.estimation.identification.identify_lumped`); None for none. A push
        inside the record otherwise puts the identified masses up to 25% off. The
        default is the families' 50 ms; on tuning trials it also takes out a
        100 ms push (README, ``tvlqr-rig``, change 8).
    balance_actuator : bool
        After t_f, balance with :func:`controllers.tracking.lqr.actuated_balance_lqr`: the
        regulator designed on the model with the assumed delay and motor lag (its
        state holds the commands in flight and the lagged force), instead of the
        plain balance gain behind a prediction that treats the lag as more delay.
    balance_command_rate : float, optional
        With ``balance_actuator``, the Bryson excursion (N/s) of the command's rate
        in the balance regulator's cost (``command_rate`` of
        :func:`controllers.tracking.lqr.actuated_balance_lqr`); None for none.
    balance_filter_lag : bool
        After t_f, tell the filter the force each command puts on the cart through
        the assumed delay and lag (its mean over each period), instead of the
        command at ``delay_steps + round(force_lag / dt)`` periods.
    balance_friction : float
        With ``balance_actuator``: after t_f, add F tanh(v / v_s) with this F (N),
        e.g. a fraction of the rig's nominal cart Coulomb friction, and v the cart
        rate (m/s) the actuated model predicts for when the command has arrived
        (the delay plus ``round(lag / dt)`` periods on); 0 for none. The filter is
        told the force, so its disturbance takes the remainder.
    balance_friction_smoothing : float
        v_s (m/s) of ``balance_friction``.
    balance_compensation_lag : float
        After t_f, the disturbance compensation subtracts the filter's estimate
        passed through a first-order low-pass of this time constant (s); 0 for none.
    balance_accel_std, balance_disturbance_std : float, optional
        The filter's ``accel_std`` and ``disturbance_std`` after t_f
        (:class:`DisturbanceKalmanEstimator`); default the swing's.
    balance_dither : float
        After t_f, add a square wave that moves the cart, through the assumed lag,
        as a square wave of this amplitude (N) applied directly would
        (:func:`dither_command`); 0 for none. Coulomb friction in the unactuated joints
        holds the plain balance in a limit cycle near 1 Hz (a describing-function
        crossing of the loop from joint torque to joint rate); a fast dither keeps
        the joints slipping, so their friction acts as a small viscous damping.
        The filter is told the force, so the dither is not fed back.
    dither_period : int
        Period of the dither in control periods (even; 4 is 50 Hz at 5 ms: fast
        enough to add little to the link rates, slow enough to pass the lag).
    balance_delay : int or "identified", optional
        The delay (periods) the balance regulator after t_f is designed for, with
        ``balance_actuator``: None (the default) for ``delay_steps``, a number for
        another, or "identified" to pick it from the record ``balance_delay_after``
        past t_f and switch to it ``lead`` later (:meth:`_identify_balance_delay`,
        :func:`balance_delay_from_residuals`). The swing keeps ``delay_steps``.
    balance_delay_after : float
        Time (s) after t_f of that identification.

    Attributes
    ----------
    events : list of str
        What each scheduled re-plan did in this episode ("replanned" or why not).
    replan_seconds : list of float
        Wall time (s) of each identification, prediction, re-plan and design, and of
        the balance's delay identification.
    pushes : list of tuple
        The push (force N, start s, end s) each identification took out of its
        record (``push_duration``).
    delay_residuals : dict of int to float or None
        With ``balance_delay="identified"``, the cart equation's residual RMS (N s)
        with each delay tried; None before that identification.
    """

    def __init__(self, trajectory: Trajectory, design: TVLQRResult, *, delay_steps: int = 0,
                 force_lag: float = 0.0, position_std=1e-3, quantization=0.0,
                 identify_at=IDENTIFY_AT, lead: float = LEAD, estimator: bool = True,
                 disturbance_compensation: bool = True, disturbance_std: float = 100.0,
                 joint_disturbance_std: float = 0.0, accel_std: float = 30.0,
                 smoother: str = "savgol", lag_model: bool = True,
                 friction_compensation: bool = False, friction_smoothing: float = 0.05,
                 cart_limit: float | None = None, Q=None, R=None,
                 balance_excursions: dict | None = None, identification: dict | None = None,
                 balance_actuator: bool = False, balance_accel_std: float | None = None,
                 balance_disturbance_std: float | None = None,
                 balance_command_rate: float | None = None,
                 balance_compensation_lag: float = 0.0, friction_scale: float = 1.0,
                 friction_level: float | None = None, friction_before_replan: bool = False,
                 balance_filter_lag: bool = False, balance_friction: float = 0.0,
                 balance_friction_smoothing: float = 0.05, balance_dither: float = 0.0,
                 dither_period: int = 4, push_duration: float | None = PUSH_DURATION,
                 balance_delay: int | str | None = None,
                 balance_delay_after: float = BALANCE_DELAY_AFTER):
        if int(delay_steps) != delay_steps or delay_steps < 0:
            raise ValueError(f"delay_steps must be a non-negative integer, got {delay_steps!r}")
        self._settings = dict(
            delay_steps=delay_steps, force_lag=force_lag, position_std=position_std,
            quantization=quantization, identify_at=tuple(identify_at), lead=lead,
            estimator=estimator, disturbance_compensation=disturbance_compensation,
            disturbance_std=disturbance_std, joint_disturbance_std=joint_disturbance_std,
            accel_std=accel_std, smoother=smoother,
            lag_model=lag_model, friction_compensation=friction_compensation,
            friction_smoothing=friction_smoothing, cart_limit=cart_limit, Q=Q, R=R,
            balance_excursions=balance_excursions, identification=identification,
            balance_actuator=balance_actuator, balance_accel_std=balance_accel_std,
            balance_disturbance_std=balance_disturbance_std,
            balance_command_rate=balance_command_rate,
            balance_compensation_lag=balance_compensation_lag, friction_scale=friction_scale,
            friction_level=friction_level, friction_before_replan=friction_before_replan,
            balance_filter_lag=balance_filter_lag, balance_friction=balance_friction,
            balance_friction_smoothing=balance_friction_smoothing,
            balance_dither=balance_dither, dither_period=dither_period,
            push_duration=push_duration, balance_delay=balance_delay,
            balance_delay_after=balance_delay_after)
        if not (np.isfinite(force_lag) and force_lag >= 0):
            raise ValueError(f"force_lag must be a non-negative time (s), got {force_lag}")
        if smoother not in ("savgol", "difference"):
            raise ValueError(f"smoother must be 'savgol' or 'difference', got {smoother!r}")
        if disturbance_compensation and not estimator:
            raise ValueError("disturbance_compensation needs the estimator")
        if balance_friction and not balance_actuator:
            raise ValueError("balance_friction needs balance_actuator (its model predicts the "
                             "cart's rate at the command's arrival)")
        if not (np.isfinite(balance_friction) and balance_friction >= 0):
            raise ValueError(f"balance_friction must be a non-negative force (N), "
                             f"got {balance_friction}")
        if not (np.isfinite(balance_friction_smoothing) and balance_friction_smoothing > 0):
            raise ValueError(f"balance_friction_smoothing must be a positive rate (m/s), "
                             f"got {balance_friction_smoothing}")
        if not (np.isfinite(balance_dither) and balance_dither >= 0):
            raise ValueError(f"balance_dither must be a non-negative force (N), "
                             f"got {balance_dither}")
        if int(dither_period) != dither_period or dither_period < 2 or dither_period % 2:
            raise ValueError(f"dither_period must be an even number of control periods >= 2, "
                             f"got {dither_period!r}")
        if not (balance_delay is None or balance_delay == "identified"
                or (isinstance(balance_delay, (int, np.integer))
                    and not isinstance(balance_delay, bool) and balance_delay >= 0)):
            raise ValueError(f"balance_delay must be None, a non-negative whole number of "
                             f"periods or 'identified', got {balance_delay!r}")
        if balance_delay is not None and not balance_actuator:
            raise ValueError("balance_delay needs balance_actuator (the regulator designed "
                             "with the delay)")
        if not (np.isfinite(balance_delay_after) and balance_delay_after >= 0):
            raise ValueError(f"balance_delay_after must be a non-negative time (s), "
                             f"got {balance_delay_after!r}")
        if push_duration is not None and not (np.isfinite(push_duration) and push_duration > 0):
            raise ValueError(f"push_duration must be a positive time (s) or None, "
                             f"got {push_duration!r}")
        if not (np.isfinite(friction_smoothing) and friction_smoothing > 0):
            raise ValueError(f"friction_smoothing must be a positive rate (m/s), "
                             f"got {friction_smoothing}")
        self.trajectory = trajectory
        self.params = trajectory.params
        self.design = design
        self.dt = dt = design.dt
        self.delay_steps = int(delay_steps)
        self.force_lag = float(force_lag)
        self.lag_model = bool(lag_model)
        self._model_lag = self.force_lag if self.lag_model else 0.0
        # The trackers' delay compensation predicts across the lag as across a delay.
        lag_steps = int(round(self.force_lag / dt)) if lag_model else 0
        self.tracker_delay = self.delay_steps + lag_steps
        nq = self.params.n_dof
        self.position_std = np.broadcast_to(np.asarray(position_std, float), (nq,)).copy()
        self.quantization = np.broadcast_to(np.asarray(quantization, float), (nq,)).copy()
        self.use_estimator = bool(estimator)
        self.disturbance_compensation = bool(disturbance_compensation)
        self.disturbance_std = float(disturbance_std)
        self.joint_disturbance_std = float(joint_disturbance_std)
        self.accel_std = float(accel_std)
        self.smoother = smoother
        self.friction_compensation = bool(friction_compensation)
        self.friction_smoothing = float(friction_smoothing)
        self.cart_limit = (0.8 * self.params.track_half_length if cart_limit is None
                           else float(cart_limit))
        if not 0 < self.cart_limit < self.params.track_half_length:
            raise ValueError(f"cart_limit must lie inside the track (0, "
                             f"{self.params.track_half_length}) m, got {self.cart_limit}")
        self.Q = design.Q if Q is None else Q
        self.R = design.R if R is None else R
        self.identification = dict(identification or {})
        if push_duration is not None:
            self.identification = {"pulse_duration": float(push_duration), **self.identification}
        self.balance_weights = (None if balance_excursions is None else
                                bryson_weights(**balance_excursions, n_links=self.params.n_links))
        # The design as given stays in self.design (to build variants from); the
        # nominal plan is tracked with the balance regulator of this controller.
        self._nominal_design = (design if self.balance_weights is None else
                                with_balance(design, ChainDynamics(self.params),
                                             *self.balance_weights))
        self.balance_actuator = bool(balance_actuator)
        # One period of the modelled lag: the decay of the lagged force and the weight of
        # its start in the period's mean (see actuator_forces).
        self._lag_decay = np.exp(-dt / self._model_lag) if self._model_lag > 0 else 0.0
        self._lag_mean = (self._model_lag / dt * (1.0 - self._lag_decay)
                          if self._model_lag > 0 else 0.0)
        self.balance_delay = balance_delay
        # The delay (periods) the balance starts with: a fixed one, else the assumed one.
        self._balance_delay0 = (int(balance_delay) if isinstance(balance_delay, (int, np.integer))
                                else self.delay_steps)
        self._nominal_actuated = self._actuated_balance(ChainDynamics(self.params), design)
        self._nominal_actuated_by_delay = {self._balance_delay0: self._nominal_actuated}
        self.dither_period = int(dither_period)
        self._dither_command = dither_command(balance_dither, self.dither_period // 2 * dt,
                                              self._model_lag)
        self.lead = float(lead)
        times = sorted(float(t) for t in identify_at)
        k_lead = int(round(self.lead / dt))
        self._schedule = [(int(round(t / dt)), int(round(t / dt)) + k_lead) for t in times]
        k_delay = design.steps + int(round(float(balance_delay_after) / dt))
        self._delay_schedule = ((k_delay, k_delay + k_lead) if balance_delay == "identified"
                                else None)
        previous = 0
        for k_id, k_sw in self._schedule:
            if not (previous <= k_id and k_id > 20 and k_sw < design.steps - 10):
                raise ValueError(f"need 0.1 s < identify_at, each after the previous switch, and "
                                 f"identify_at + lead < t_f - 10 dt; got identify_at={times}, "
                                 f"lead={lead}, t_f={trajectory.tf}")
            previous = k_sw
        # Build the re-planning NLPs and the regressor now, not in mid-swing.
        for _, k_sw in self._schedule:
            replan_problem(self.params, trajectory.tf - k_sw * dt)
        momentum_regressor(self.params.n_links, float(self.params.gravity))
        self.reset()

    def settings(self) -> dict:
        """The keyword arguments this controller was built with (to build a variant)."""
        return dict(self._settings)

    # --- construction of trackers ----------------------------------------------------
    def _actuated_balance(self, dynamics, design, delay_steps=None):
        """The balance regulator with the delay (default the balance's first) and the lag.

        None if not asked for.
        """
        if not self.balance_actuator:
            return None
        Q, R = self.balance_weights if self.balance_weights is not None else (design.Q, design.R)
        delay = self._balance_delay0 if delay_steps is None else int(delay_steps)
        return actuated_balance_lqr(dynamics, Q, R, self.dt, delay_steps=delay,
                                    lag=self._model_lag,
                                    command_rate=self._settings["balance_command_rate"])

    def _tracker(self, trajectory, design) -> TVLQRController:
        tracker = TVLQRController(trajectory, design=design, delay_steps=self.tracker_delay)
        if self.use_estimator:
            tracker.estimator = DisturbanceKalmanEstimator(
                design, position_std=np.maximum(self.position_std, 1e-4),
                quantization=self.quantization, accel_std=self.accel_std,
                disturbance_std=self.disturbance_std,
                joint_disturbance_std=self.joint_disturbance_std,
                balance_accel_std=self._settings["balance_accel_std"],
                balance_disturbance_std=self._settings["balance_disturbance_std"])
            tracker.reset()
        return tracker

    def reset(self):
        """Start a new episode on the nominal plan."""
        if not hasattr(self, "_nominal_tracker"):
            self._nominal_tracker = self._tracker(self.trajectory, self._nominal_design)
        self._nominal_tracker.reset()
        self._plan = _Plan(self._nominal_tracker, 0, self.trajectory, None, 0.0,
                           self._nominal_actuated)
        # The trackers' own commands (without compensation) and their lagged force on the
        # cart at the start of the next period, for the actuated balance regulator.
        self._track_commands, self._lag_force = [], 0.0
        # The delay (periods) of the balance's bookkeeping: its regulator, the commands in
        # flight and the force the filter is told; and each command's mean force on the
        # cart over the period it reaches, whatever the delay.
        self._balance_delay = self._balance_delay0
        self._arrivals = []
        self._pending_delay = None
        self.delay_residuals = None
        self._d_smooth = 0.0
        self._f_ahead = 0.0
        self._arrival_rate = 0.0
        self._pending = None
        self._positions, self._states, self._references, self._commands = [], [], [], []
        self._differenced = []  # the observation's states, rates as the driver gives them
        self.events = []
        self.replan_seconds = []
        self.pushes = []
        self._background_seconds = 0.0

    # --- protocols -------------------------------------------------------------------
    @property
    def background_lead(self) -> float:
        """Time (s) from an identification to its switch: what a re-plan may take on a rig."""
        return self.lead

    def background_seconds(self) -> float:
        """Wall time (s) of the identification and re-plan inside the last ``act()`` (0 if none)."""
        return self._background_seconds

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
        return {"events": list(self.events), "replan_seconds": list(self.replan_seconds),
                "switch_times": [k_sw * self.dt for _, k_sw in self._schedule],
                "cart_coulomb": self._plan.cart_coulomb, "pushes": [list(p) for p in self.pushes],
                "balance_delay": int(self._balance_delay),
                "delay_residuals": (None if self.delay_residuals is None else
                                    {str(d): r for d, r in self.delay_residuals.items()}),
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
            The environment's observation; with the estimator its rate entries are
            never read.
        """
        k = int(round(float(t) / self.dt))
        self._background_seconds = 0.0
        n = self.params.n_links
        obs = np.array(observation, dtype=float)
        if self.use_estimator:
            obs[1 + 2 * n:] = 0.0  # the rates a rig's driver differences are not used
        measured = state_from_observation(obs, n)
        if self._pending is not None and k == self._pending[0]:
            self._switch(k)
        if self._pending_delay is not None and k == self._pending_delay[0]:
            self._switch_balance_delay(k, self._pending_delay[1])
        plan = self._plan
        tracker = plan.tracker
        kl = k - plan.offset
        if plan.actuated is not None and kl >= tracker.design.steps:
            u_track = self._balance_act(plan, kl, measured)
        else:
            u_track = tracker.act(kl * self.dt, obs)
        x_hat = self._estimated_state(plan, kl, measured)
        comp = 0.0
        coulomb = self._coulomb(plan)
        if self.friction_compensation and coulomb > 0:
            comp += coulomb * np.tanh(x_hat[n + 1] / self.friction_smoothing)
        if (self._settings["balance_friction"] > 0 and plan.actuated is not None
                and kl >= tracker.design.steps):
            comp += self._settings["balance_friction"] * np.tanh(
                self._arrival_rate / self._settings["balance_friction_smoothing"])
        if self.disturbance_compensation:
            d_hat = tracker.estimator.disturbance
            tau = self._settings["balance_compensation_lag"]
            if tau and kl >= tracker.design.steps:
                # After t_f, compensate a low-passed estimate: the friction it follows is
                # slow but for its reversals, the encoder noise in d_hat is not.
                self._d_smooth += (d_hat - self._d_smooth) * (1.0 - np.exp(-self.dt / tau))
                d_hat = self._d_smooth
            else:
                self._d_smooth = d_hat
            comp -= d_hat
        limit = tracker.force_limit
        if self._dither_command and kl >= tracker.design.steps:
            half = self.dither_period // 2
            comp += self._dither_command * (1.0 if (kl - tracker.design.steps) % (2 * half) < half
                                            else -1.0)
        u = float(np.clip(u_track + comp, -limit, limit))
        # The mean force of u on the cart over the period it reaches, D periods on, through
        # the modelled lag (the state f_ahead is the lagged force at that period's start).
        arrives = u + (self._f_ahead - u) * self._lag_mean
        self._f_ahead = u + (self._f_ahead - u) * self._lag_decay
        if tracker.estimator is not None:
            if self._settings["balance_filter_lag"] and kl >= tracker.design.steps:
                # After t_f the filter is told the force as the lag model has it, at the
                # step it acts, rather than the command at delay + round(lag / dt) steps.
                tracker.estimator.command(kl + self._balance_delay, arrives)
            else:
                k_apply = kl + tracker.delay_steps
                tracker.estimator.command(k_apply,
                                          tracker.estimator.applied(k_apply) + (u - u_track))
        self._positions.append(measured[:n + 1])
        self._states.append(x_hat)
        self._differenced.append(state_from_observation(observation, n))
        self._references.append(plan.reference_state(kl))
        self._commands.append(u)
        self._track_commands.append(u_track)
        self._arrivals.append(arrives)
        if self._model_lag > 0:
            D = self._balance_delay
            arriving = self._track_commands[k - D] if k >= D else 0.0
            self._lag_force = arriving + (self._lag_force - arriving) * self._lag_decay
        for k_id, k_sw in self._schedule:
            if k == k_id:
                start = time.perf_counter()
                self._replan(k, k_sw)
                self._background_seconds = time.perf_counter() - start
                self.replan_seconds.append(self._background_seconds)
        if self._delay_schedule is not None and k == self._delay_schedule[0]:
            start = time.perf_counter()
            self._identify_balance_delay(k, self._delay_schedule[1])
            self._background_seconds = time.perf_counter() - start
            self.replan_seconds.append(self._background_seconds)
        return u

    def _coulomb(self, plan: _Plan) -> float:
        """The Coulomb level (N) the friction compensation assumes on this plan."""
        level = self._settings["friction_level"]
        if level is None:
            level = plan.cart_coulomb
        elif plan.model is None and not self._settings["friction_before_replan"]:
            level = 0.0
        return float(self._settings["friction_scale"] * level)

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
        D = self._balance_delay
        in_flight = ([0.0] * D + self._track_commands)[len(self._track_commands):] if D else []
        previous = self._track_commands[-1] if self._track_commands else 0.0
        u = float(np.clip(balance.command(error, self._lag_force, in_flight, previous),
                          -tracker.force_limit, tracker.force_limit))
        if est is not None and not self._settings["balance_filter_lag"]:
            est.command(k_local + tracker.delay_steps, u)
        if self._settings["balance_friction"] > 0:
            # The cart's rate when this command has arrived and risen through the lag:
            # friction compensation must have the sign friction will have then.
            z = np.concatenate([error, [self._lag_force][:balance.n_lag], in_flight,
                                [previous][:int(balance.memory)]])
            for _ in range(D + int(round(self._model_lag / self.dt))):
                z = balance.Ad @ z + balance.Bd[:, 0] * u
            self._arrival_rate = float(z[self.params.n_dof])
        return u

    # --- identification, prediction, re-planning ------------------------------------
    def _recorded_states(self, k):
        """The states identification sees at steps 0..k, shape (k+1, 2(N+1))."""
        if self.smoother == "savgol":
            return smoothed_states(np.array(self._positions[:k + 1]), self.dt)
        return np.array(self._differenced[:k + 1])

    def _identify(self, k):
        """The identified model and cart Coulomb friction from steps 0..k, or (None, why)."""
        dt = self.dt
        states = self._recorded_states(k)
        forces, _ = actuator_forces(self._commands[:k], self.delay_steps, self._model_lag, dt)
        try:
            result = identify_lumped(states, forces, dt, self.params,
                                     instruments=np.array(self._references[:k + 1]),
                                     **self.identification)
            if result.pulse is not None:
                self.pushes.append(result.pulse)
            return params_from_lumped(result.theta, self.params), max(result.cart_coulomb, 0.0)
        except ValueError as exc:
            return None, f"identification rejected: {exc}"

    def _predict(self, dynamics, k, k_to):
        """The state at step k_to from the estimate at step k, under the current plan."""
        dt, n = self.dt, self.params.n_links
        plan = self._plan
        x = np.array(self._states[k], float)
        # The lagged force at the start of period k and the commands that reach the cart.
        _, f = actuator_forces(self._commands[:k], self.delay_steps, self._model_lag, dt)
        shadow = TVLQRController(plan.trajectory, design=plan.tracker.design,
                                 delay_steps=self.tracker_delay)
        shadow.take_over(self._commands, k + 1 - plan.offset)
        commands = list(self._commands)
        h = dt / _PREDICT_SUBSTEPS
        for j in range(k, k_to):
            if j > k:
                commands.append(shadow.act((j - plan.offset) * dt, observation_from_state(x, n)))
            c = commands[j - self.delay_steps] if j >= self.delay_steps else 0.0
            lag = self._model_lag

            def force(s, f0=f, c=c):
                return c if lag == 0 else c + (f0 - c) * np.exp(-s / lag)
            for i in range(_PREDICT_SUBSTEPS):
                s = i * h
                k1 = dynamics.f(x, force(s))
                k2 = dynamics.f(x + 0.5 * h * k1, force(s + 0.5 * h))
                k3 = dynamics.f(x + 0.5 * h * k2, force(s + 0.5 * h))
                k4 = dynamics.f(x + h * k3, force(s + h))
                x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            f = force(dt)
        return x

    def _replan(self, k, k_sw):
        model, friction = self._identify(k)
        if model is None:
            self.events.append(friction)
            return
        dynamics = ChainDynamics(model)
        x_switch = self._predict(dynamics, k, k_sw)
        plan = self._plan
        # Angles on the branch of the plan being tracked, which the guess continues.
        x_ref = plan.reference_state(k_sw - plan.offset)
        x_switch = x_ref + wrap_angle_error(x_switch - x_ref, self.params.n_dof)
        horizon = self.trajectory.tf - k_sw * self.dt
        t0 = (k_sw - plan.offset) * self.dt

        def guess(t, trajectory=plan.trajectory):
            tt = np.asarray(t, float) + t0
            return trajectory.state(tt), trajectory.control(tt)
        try:
            new = replan(x_switch, horizon, model, guess, cart_limit=self.cart_limit)
        except SolverDidNotConverge as exc:
            self.events.append(f"re-plan did not converge: {exc}")
            return
        design = design_tvlqr(new, dt=self.dt, Q=self.Q, R=self.R, dynamics=dynamics,
                              substeps=_DESIGN_SUBSTEPS)
        if self.balance_weights is not None:
            design = with_balance(design, dynamics, *self.balance_weights)
        self._pending = (k_sw, _Plan(self._tracker(new, design), k_sw, new, model, friction,
                                     self._actuated_balance(dynamics, design)))
        self.events.append("replanned")

    def _identify_balance_delay(self, k, k_sw):
        """Pick the balance's delay from steps 0..k, to take effect at step k_sw.

        Each candidate, the assumed delay and up to ``_DELAY_SEARCH`` periods either
        side, is identified on the whole record (the swing and the catch at the top,
        whose large and fast forces show the latency best) with the assumed lag, and
        :func:`balance_delay_from_residuals` decides from the cart row's residuals.
        What it measures is the actuator's latency as a whole: a lag longer than the
        assumed one shows as a longer delay.
        """
        dt = self.dt
        states = self._recorded_states(k)
        instruments = np.array(self._references[:k + 1])
        residuals = {}
        D = self.delay_steps
        for d in range(max(0, D - _DELAY_SEARCH), D + _DELAY_SEARCH + 1):
            forces, _ = actuator_forces(self._commands[:k], d, self._model_lag, dt)
            try:
                result = identify_lumped(states, forces, dt, self.params,
                                         instruments=instruments, **self.identification)
            except ValueError:
                continue
            residuals[d] = float(result.residual_rms[0])
        self.delay_residuals = residuals
        if not residuals:
            return
        best = balance_delay_from_residuals(residuals, D)
        if best is None:
            return
        plan = self._plan
        if plan.model is not None:
            actuated = self._actuated_balance(ChainDynamics(plan.model), plan.tracker.design, best)
        else:
            # The nominal plan's regulators serve every episode that keeps it.
            cache = self._nominal_actuated_by_delay
            if best not in cache:
                cache[best] = self._actuated_balance(ChainDynamics(self.params),
                                                     plan.tracker.design, best)
            actuated = cache[best]
        self._pending_delay = (k_sw, (best, actuated))

    def _switch_balance_delay(self, k, pending):
        """From step k on, balance with another delay (periods) and its regulator."""
        delay, actuated = pending
        self._pending_delay = None
        plan = self._plan
        kl = k - plan.offset
        if plan.actuated is None or kl < plan.tracker.design.steps:
            return
        plan.actuated = actuated
        self._balance_delay = delay
        if self._model_lag > 0:
            _, self._lag_force = actuator_forces(self._track_commands, delay, self._model_lag,
                                                 self.dt)
        est = plan.tracker.estimator
        if est is not None and self._settings["balance_filter_lag"]:
            # The forces in flight, as the new delay has them.
            est.forget_commands(kl)
            for j in range(kl, kl + delay):
                c = j + plan.offset - delay
                est.command(j, self._arrivals[c] if c >= 0 else 0.0)

    def _switch(self, k):
        """Hand over from the current plan to the pending one at step k."""
        _, new = self._pending
        self._pending = None
        old = self._plan
        D = self.tracker_delay
        in_flight = self._commands[len(self._commands) - D:] if D else []
        new.tracker.take_over(in_flight, 0)
        old_est, new_est = old.tracker.estimator, new.tracker.estimator
        if new_est is not None:
            z, P = old_est.prior(k - old.offset)
            n = self.params.n_state
            x_prior = old.reference_state(k - old.offset) + z[:n]
            error = wrap_angle_error(x_prior - new.reference_state(0), self.params.n_dof)
            applied = {j: c - new.feedforward(j) for j, c in enumerate(in_flight)}
            new_est.start(0, error, z[n:], P, applied)
        self._plan = new
