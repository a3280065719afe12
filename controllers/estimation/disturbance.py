"""A Kalman filter on encoder positions that also estimates the disturbances on the pendulum.

It extends the position-only filter (:mod:`controllers.estimation.kalman`) by a force on the
cart and accelerations of the links that the model does not have; subtracted from the force,
the cart's makes a disturbance observer.
"""

from __future__ import annotations

import numpy as np

from dip_env.model import wrap_angle

from controllers.estimation.kalman import encoder_noise

__all__ = ["DisturbanceKalmanEstimator"]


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
    initial_rate_variance : float
        Prior variance ((m/s)^2, (rad/s)^2) of each rate's error at the start; the
        default, (0.1)^2, was set on the DIP.
    initial_disturbance_variance : float
        Prior variance (N^2) of d at the start; the default, (2 N)^2, was set on the DIP.
    initial_joint_accel_variance : float
        Prior variance ((rad/s^2)^2) of each a at the start; the default, (2 rad/s^2)^2,
        was set on the DIP.
    """

    def __init__(self, design, *, position_std=1e-3, quantization=0.0,
                 accel_std=30.0, disturbance_std=100.0, joint_disturbance_std=0.0,
                 balance_accel_std=None, balance_disturbance_std=None,
                 initial_rate_variance=1e-2, initial_disturbance_variance=4.0,
                 initial_joint_accel_variance=4.0):
        self.design = design
        n = design.x_ref.shape[1]
        nq = n // 2
        pos_var, accel = encoder_noise(position_std, quantization, accel_std, nq)
        for name, value in (("disturbance_std", disturbance_std),
                            ("joint_disturbance_std", joint_disturbance_std),
                            ("initial_rate_variance", initial_rate_variance),
                            ("initial_disturbance_variance", initial_disturbance_variance),
                            ("initial_joint_accel_variance", initial_joint_accel_variance)):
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
        self._P0 = np.diag(np.concatenate([
            pos_var, np.full(nq, initial_rate_variance), [initial_disturbance_variance],
            np.full(n_joint, initial_joint_accel_variance)]))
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
