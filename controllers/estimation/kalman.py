"""Velocity estimation from position encoders: a Kalman filter on the sampled linearisation.

When only the cart and link encoders are read, the rates must be estimated. The
filter runs on the tracking error e = x - x_ref, whose dynamics along the
reference are the TVLQR design's ``e_{k+1} = Ad[k] e_k + Bd[k] du_k + w_k``
(after t_f, the upright linearisation), with the measurement
``y_k = C e_k + v_k`` of the N+1 positions. Quantisation of resolution q adds
variance q^2/12 to the encoder noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from dip_env.model import PendulumParams, wrap_angle

from controllers._batched import matvec_rows
from controllers.derived import scaling
from controllers.tuning import load_settings

__all__ = ["Estimator", "PositionKalmanEstimator", "KalmanSettings", "encoder_noise"]


@runtime_checkable
class Estimator(Protocol):
    """What :class:`controllers.tracking.tvlqr.TVLQRController` asks of a state estimator.

    Every control step k the controller calls, in this order:

    1. ``update(k, measured_error)`` with the measured state minus the reference,
       shape (2(N+1),) with wrapped angles; it returns the estimate of that error,
       same shape, which the feedback uses;
    2. ``command(k_apply, du)`` with the force deviation du (N) from the
       feedforward that it sent, and the step k_apply = k + delay at which it
       will act on the cart.

    ``reset()`` is called at the start of every episode.
    """

    def reset(self) -> None:
        """Start a new episode."""
        ...

    def update(self, k: int, measured_error: np.ndarray) -> np.ndarray:
        """The estimate of the tracking error at step ``k``, shape (2(N+1),)."""
        ...

    def command(self, k: int, du: float) -> None:
        """The force deviation ``du`` (N) sent, acting on the cart from step ``k``."""
        ...


def encoder_noise(position_std, quantization, accel_std, n_positions: int):
    """The encoder variances and process accelerations of a position-only filter, checked.

    Parameters
    ----------
    position_std, quantization, accel_std : float or array_like, shape (N+1,)
        Encoder noise std and resolution (m, rad), and the std of the unmodelled
        accelerations (m/s^2, rad/s^2).
    n_positions : int
        N + 1.

    Returns
    -------
    pos_var : ndarray, shape (N+1,)
        Measurement variances: noise plus q^2/12 of quantisation.
    accel : ndarray, shape (N+1,)

    Raises
    ------
    ValueError
        For a measurement variance that is not positive and finite, or a negative or
        non-finite ``accel_std``.
    """
    nq = int(n_positions)
    pos_var = np.broadcast_to(np.asarray(position_std, float) ** 2, (nq,)) \
        + np.broadcast_to(np.asarray(quantization, float) ** 2 / 12.0, (nq,))
    if np.any(pos_var <= 0) or not np.all(np.isfinite(pos_var)):
        raise ValueError("position_std and quantization must give a positive, finite "
                         f"measurement variance, got {pos_var}")
    accel = np.broadcast_to(np.asarray(accel_std, float), (nq,))
    if np.any(accel < 0) or not np.all(np.isfinite(accel)):
        raise ValueError(f"accel_std must be non-negative and finite, got {accel_std}")
    return pos_var, accel


@dataclass(frozen=True)
class KalmanSettings:
    """The noise model of ``tvlqr-kf``'s filter (:class:`PositionKalmanEstimator`).

    The defaults are the DIP's; a pendulum nobody tuned gets them :meth:`derived` by rule.

    Attributes
    ----------
    accel_std : float
        Standard deviation (m/s^2, rad/s^2) of the unmodelled accelerations
        (:class:`PositionKalmanEstimator`'s ``accel_std``; 30, chosen on the DIP's
        ``realistic``).
    initial_rate_variance : float
        Prior variance ((m/s)^2, (rad/s)^2) of each rate's error at the start.
    """

    accel_std: float = 30.0
    initial_rate_variance: float = 1e-2

    def __post_init__(self):
        for name in ("accel_std", "initial_rate_variance"):
            value = getattr(self, name)
            if (isinstance(value, bool) or not isinstance(value, (int, float))
                    or not math.isfinite(value) or value < 0):
                raise ValueError(f"KalmanSettings.{name} must be a finite number >= 0, "
                                 f"got {value!r}")

    @classmethod
    def for_pendulum(cls, params: PendulumParams) -> "KalmanSettings":
        """The settings of a pendulum (:func:`controllers.tuning.load_settings`, topic
        ``"kalman"``): a shipped pendulum's file or the defaults, any other's derived."""
        return load_settings(cls, params, "kalman")

    @classmethod
    def derived(cls, params: PendulumParams, reference: PendulumParams,
                tuned: "KalmanSettings") -> "KalmanSettings":
        """The settings of a pendulum nobody tuned, from those of ``reference``: the
        accelerations by the natural frequency squared, the rates' prior variance by its
        square, as the rig's filter (:mod:`controllers.derived`)."""
        s = scaling(params, reference)
        return cls(accel_std=tuned.accel_std * s.acceleration,
                   initial_rate_variance=tuned.initial_rate_variance * s.rate ** 2)


class PositionKalmanEstimator:
    """Time-varying Kalman filter for the tracking error from positions only.

    Parameters
    ----------
    design : controllers.tracking.tvlqr.TVLQRResult
        Supplies Ad[k], Bd[k] along the reference and the balance linearisation.
    position_std : float or array_like, shape (N+1,)
        Encoder noise standard deviation (m for the cart, rad for the angles).
    quantization : float or array_like, shape (N+1,)
        Encoder resolution (same units); 0 for none.
    accel_std : float or array_like, shape (N+1,)
        Standard deviation of the unmodelled accelerations (m/s^2, rad/s^2) driving
        the process noise: model error, friction and force noise. The default, 30,
        was chosen on tuning trials (run seed 1000) of the ``realistic`` scenario:
        on 100 trials, 10, 30 and 100 succeed in 97, 98 and 98 (the same within the
        binomial noise) with a mean effort of 144, 186 and 547 N^2 s: larger values
        pass encoder noise on to the force. 30 is the lowest with the best count.
        At 2 the filter trusts the model so much that Coulomb friction drives a
        0.1 rad limit cycle (0/16 trials; 15/32 at 5). Other pendulums get it scaled
        (:class:`KalmanSettings`).
    initial_rate_variance : float
        Prior variance ((m/s)^2, (rad/s)^2) of each rate's error at the start.
    """

    def __init__(self, design, *, position_std=1e-3, quantization=0.0, accel_std=30.0,
                 initial_rate_variance=1e-2):
        self.design = design
        n = design.x_ref.shape[1]
        nq = n // 2
        self._n, self._nq = n, nq
        pos_var, accel = encoder_noise(position_std, quantization, accel_std, nq)
        dt = design.dt
        # Piecewise-constant white acceleration over one period.
        G = np.vstack([0.5 * dt ** 2 * np.eye(nq), dt * np.eye(nq)])
        self._W = G @ np.diag(accel ** 2) @ G.T
        self._V = np.diag(pos_var)
        self._C = np.hstack([np.eye(nq), np.zeros((nq, nq))])
        if not (np.isfinite(initial_rate_variance) and initial_rate_variance >= 0):
            raise ValueError("initial_rate_variance must be non-negative and finite, "
                             f"got {initial_rate_variance}")
        self._P0 = np.diag(np.concatenate([pos_var, np.full(nq, initial_rate_variance)]))
        self.reset()

    def reset(self):
        """Start from zero error at rest with the prior covariance."""
        self._e = np.zeros(self._n)
        self._P = self._P0.copy()
        self._last_k = None
        self._applied = {}

    def command(self, k, du):
        """Record the force deviation du (N) that will act during step k."""
        self._applied[int(k)] = float(du)

    def _linearisation(self, k):
        d = self.design
        if k < d.steps:
            return d.Ad[k], d.Bd[k, :, 0]
        return d.balance.Ad, d.balance.Bd[:, 0]

    def update(self, k, measured_error):
        """Predict to step k and correct with the measured positions.

        Parameters
        ----------
        k : int
            Control step index.
        measured_error : ndarray, shape (n,)
            Measured state minus reference; only the first N+1 (positions) are used.

        Returns
        -------
        ndarray, shape (n,)
            The error estimate at step k.
        """
        if self._last_k is not None:
            for j in range(self._last_k, k):
                Ad, Bd = self._linearisation(j)
                self._e = Ad @ self._e + Bd * self._applied.pop(j, 0.0)
                self._P = Ad @ self._P @ Ad.T + self._W
        self._last_k = k
        C = self._C
        innovation = np.asarray(measured_error, float)[:self._nq] - C @ self._e
        innovation[1:] = wrap_angle(innovation[1:])
        gain, self._P = self._correct_covariance(self._P)
        self._e = self._e + gain @ innovation
        return self._e.copy()

    def _correct_covariance(self, P):
        """Kalman gain (n, N+1) and corrected covariance for the prior covariance P."""
        C = self._C
        S = C @ P @ C.T + self._V
        gain = np.linalg.solve(S, C @ P).T
        I_KC = np.eye(self._n) - gain @ C
        return gain, I_KC @ P @ I_KC.T + gain @ self._V @ gain.T

    # --- lockstep episodes (used by TVLQRController.act_batch) ------------------------------
    def reset_batch(self, n_trials: int):
        """Start ``n_trials`` filters, all at zero error with the prior covariance.

        The covariance does not depend on the measurements, so the batch shares one;
        only the estimates (B, n) differ.
        """
        self._e_batch = np.zeros((int(n_trials), self._n))
        self._P_batch = self._P0.copy()
        self._last_k_batch = None
        self._applied_batch = {}
        # The covariances of the steps 0, 1, 2, ... in a row, as computed, are the same
        # in every batch of this design: the gains of later batches are looked up.
        if getattr(self, "_gains_design", None) is not self.design:
            self._gains, self._gains_design = [], self.design
        self._in_order = True

    def command_batch(self, k, du):
        """Record the force deviations du (B,) (N) that will act during step k."""
        self._applied_batch[int(k)] = np.array(du, float)

    def update_batch(self, k, measured_errors):
        """:meth:`update` for every row: predict to step k and correct.

        Parameters
        ----------
        k : int
            Control step index.
        measured_errors : ndarray, shape (B, n)
            Measured state minus reference, one row per episode.

        Returns
        -------
        ndarray, shape (B, n)
            The error estimates, row b exactly what :meth:`update` gives episode b.

        Raises
        ------
        ValueError
            Before :meth:`reset_batch`, or for errors of the wrong shape.
        """
        if not hasattr(self, "_e_batch"):
            raise ValueError("call reset_batch(n_trials) before update_batch")
        measured_errors = np.asarray(measured_errors, float)
        if measured_errors.shape != self._e_batch.shape:
            raise ValueError(f"measured_errors must have shape {self._e_batch.shape}, "
                             f"got {measured_errors.shape}")
        last = self._last_k_batch
        self._in_order = self._in_order and k == (0 if last is None else last + 1)
        cached = self._in_order and k < len(self._gains)
        if last is not None:
            for j in range(last, k):
                Ad, Bd = self._linearisation(j)
                du = self._applied_batch.pop(j, None)
                drive = Bd * 0.0 if du is None else Bd * du[:, None]
                self._e_batch = matvec_rows(Ad, self._e_batch) + drive
                if not cached:
                    self._P_batch = Ad @ self._P_batch @ Ad.T + self._W
        self._last_k_batch = k
        innovation = measured_errors[:, :self._nq] - matvec_rows(self._C, self._e_batch)
        innovation[:, 1:] = wrap_angle(innovation[:, 1:])
        if cached:
            gain, self._P_batch = self._gains[k]
        else:
            gain, self._P_batch = self._correct_covariance(self._P_batch)
            if self._in_order and k == len(self._gains):
                self._gains.append((gain, self._P_batch))
        self._e_batch = self._e_batch + matvec_rows(gain, innovation)
        return self._e_batch.copy()
