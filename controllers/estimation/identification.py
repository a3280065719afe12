"""Least-squares identification of the lumped parameters from a measured swing.

The equations of motion are linear in the lumped parameters theta
(:func:`dip_env.model.lumped_parameters`). Written for the generalised momentum
p = D(q) q', they need no accelerations, which noisy encoders cannot give:

    dp/dt = tau - b - h + D'(q) q' = tau + Y_f(q, q') theta,   p = Y_p(q, q') theta.

Multiplying by a modulating function phi(t) = sin^2(pi (t - t_a) / T), which
vanishes at both ends of a window [t_a, t_a + T], and integrating by parts,

    -(int phi' Y_p dt + int phi Y_f dt) theta + F_c int phi sign(x') dt e_0 = int phi tau dt,

with the cart's Coulomb friction F_c as one more unknown (and, if asked for, the
force of one push on the cart, located by trying every start). Each window gives
N + 1 linear equations in which the measured rates are averaged over the window
rather than differentiated. The integrals of the samples use Simpson's rule;
the held (zero-order-hold) force is integrated exactly.

The estimate combines the window equations, each row weighted by its residual
scatter, with a Gaussian prior centred on the nominal model. Noise in the
measured states also sits in the regressors and biases plain least squares
towards zero (by 4-9% on the ``hard`` scenario, 20-40% at a rate noise of
0.1); given noise-free instruments close to the measured states (the reference
the controller tracks), the normal equations use their regressors on the left
(instrumental variables), which removes that bias.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from dip_env.model import PendulumParams, lumped_parameter_names, lumped_parameters, lumped_terms
from dip_env.model.scales import pendulum_scales

from controllers.optimal.jit import compiled_evaluator

__all__ = ["DAMPING_FLOOR", "MomentumRegressor", "momentum_regressor", "IdentificationResult",
           "identify_lumped", "identify_lumped_candidates"]

#: The smallest joint damping the prior's spread is relative to, as a fraction of the
#: pendulum's damping unit: its gravity moment sum_i m_i a_i g (N m) over its natural
#: frequency (rad/s), :func:`dip_env.model.scales.pendulum_scales`. It keeps the prior of a
#: pendulum without damping well posed. 2.4e-3 is 1e-3 N m s on the paper's DIP, the floor
#: this used to be for every pendulum; held at 1e-3 N m s, the tiny DIP of
#: ``benchmarks/pendulums/`` (damping 5e-4 N m s, 1/76 of the DIP's unit) had a damping prior
#: twice as wide as its own 30% and identified its dampings 16% off at the median, 45% at
#: worst (docs/design/adaptive.md).
DAMPING_FLOOR = 2.4e-3


class MomentumRegressor:
    """Y_p(x) and Y_f(x) of the momentum form for an N-link chain, built once.

    Parameters
    ----------
    n_links : int
        N.
    gravity : float
        g (m/s^2).
    """

    def __init__(self, n_links: int, gravity: float):
        self.n_links = n = int(n_links)
        self.names = lumped_parameter_names(n)
        nq = n + 1
        theta = ca.SX.sym("theta", len(self.names))
        x = ca.SX.sym("x", 2 * nq)
        q, qd = x[:nq], x[nq:]
        D, b, h = lumped_terms(theta, q, qd, float(gravity), n)
        momentum = ca.mtimes(D, qd)
        # D'(q) q' = (dp/dq) q' with q' held: the part of dp/dt the equations do not give.
        force = ca.jtimes(momentum, q, qd) - b - h
        # Compiled (cached between processes), it runs about 7 times faster than in CasADi's
        # virtual machine, to the same bits: a re-plan builds it for every record it fits.
        self._yp_yf = compiled_evaluator(ca.Function(
            f"momentum_regressor_{n}links", [x],
            [ca.jacobian(momentum, theta), ca.jacobian(force, theta)]))

    def __call__(self, states):
        """Regressors at many states.

        Parameters
        ----------
        states : ndarray, shape (m, 2(N+1))

        Returns
        -------
        Yp, Yf : ndarray, shape (m, N+1, n_theta)
        """
        states = np.atleast_2d(np.asarray(states, float))
        m, nx = states.shape
        nq, nt = self.n_links + 1, len(self.names)
        yp, yf = self._yp_yf(states.T)
        # CasADi stacks the mapped (nq, nt) blocks side by side.
        yp = np.asarray(yp).reshape(nq, m, nt).transpose(1, 0, 2)
        yf = np.asarray(yf).reshape(nq, m, nt).transpose(1, 0, 2)
        return yp, yf


@lru_cache(maxsize=4)
def momentum_regressor(n_links: int, gravity: float) -> MomentumRegressor:
    """The cached :class:`MomentumRegressor` for N links and g (m/s^2)."""
    return MomentumRegressor(n_links, gravity)


@dataclass(frozen=True)
class IdentificationResult:
    """Outcome of :func:`identify_lumped`.

    Attributes
    ----------
    theta : ndarray, shape (n_theta,)
        Estimated lumped parameters, ordered as ``names``.
    theta_std : ndarray, shape (n_theta,)
        Rough standard deviations: the instrumental-variable sandwich
        H^-1 (Z'Z + P) H^-T of the weighted equations (H = Z'A + P, P the prior's
        precision), which stays positive where H is not symmetric. Overlapping windows
        make them optimistic.
    cart_coulomb : float
        Estimated Coulomb friction of the cart (N).
    names : list of str
    windows : int
        Number of windows used.
    residual_rms : ndarray, shape (N+1,)
        RMS of the weighted fit's residuals per equation (N s, N m s).
    pulse : tuple of float, optional
        With ``pulse_duration``, the force pulse on the cart taken out of the fit:
        (force N, start s, end s), times from the first sample; otherwise None.
    """

    theta: np.ndarray
    theta_std: np.ndarray
    cart_coulomb: float
    names: list
    windows: int
    residual_rms: np.ndarray
    pulse: tuple | None = None


def _window_matrix(reg, states, dt, window, stride):
    """The left side A of the modulated window equations A [theta, F_c] = rhs, shape
    (w, N+1, n_theta+1), from the m+1 states."""
    nq = reg.n_links + 1
    m = states.shape[0] - 1
    yp, yf = reg(states)
    nt = len(reg.names)
    sgn = np.sign(states[:, nq])
    # Modulating function phi = sin^2(pi s / T) on each window: it vanishes at both ends, so
    # int phi dp/dt = -int phi' p, and the noisy momentum is averaged over the window.
    span = window * dt
    s = np.arange(window + 1) * dt
    # Simpson's rule: the trapezoidal rule's O((pi dt / T)^2) error would bias theta by ~1%.
    simpson = np.ones(window + 1)
    simpson[1:-1:2], simpson[2:-1:2] = 4.0, 2.0
    simpson *= dt / 3
    phi = simpson * np.sin(np.pi * s / span) ** 2
    phi_dot = simpson * (np.pi / span) * np.sin(2 * np.pi * s / span)
    starts = np.arange(0, m - window + 1, stride)
    A = np.zeros((starts.size, nq, nt + 1))
    for r, a in enumerate(starts):
        sl = slice(a, a + window + 1)
        A[r, :, :nt] = -(np.einsum("k,kij->ij", phi_dot, yp[sl]) + np.einsum("k,kij->ij", phi, yf[sl]))
        A[r, 0, nt] = np.dot(phi, sgn[sl])
    return A


def _window_forces(forces, n_links, dt, window, stride):
    """The right side rhs of the window equations, shape (w, N+1), from the m held forces:
    the applied force enters the cart row only."""
    m = forces.shape[0]
    phi_interval = _phi_over_intervals(window, dt)
    starts = np.arange(0, m - window + 1, stride)
    rhs = np.zeros((starts.size, n_links + 1))
    for r, a in enumerate(starts):
        rhs[r, 0] = np.dot(phi_interval, forces[a:a + window])
    return rhs


def _phi_over_intervals(window, dt):
    """The exact integral of phi over each of a window's intervals (s), shape (window,).

    A force held over an interval enters the cart row with this weight.
    """
    span = window * dt
    s = np.arange(window + 1) * dt
    return np.diff(s / 2 - span / (4 * np.pi) * np.sin(2 * np.pi * s / span))


def _force_map(m, dt, window, stride):
    """P, shape (w, m): the cart row's right-hand side of each window is P @ (held forces)."""
    phi_interval = _phi_over_intervals(window, dt)
    starts = np.arange(0, m - window + 1, stride)
    P = np.zeros((starts.size, m))
    for r, a in enumerate(starts):
        P[r, a:a + window] = phi_interval
    return P


def _pulse_objectives(A, Z, rhs, row_std, prior_mean, prior_std, columns, pulse_std):
    """The MAP objective of the fit with each candidate pulse column, shape (k,).

    One weighted normal matrix serves every candidate: a pulse adds one row and column
    to it (the pulse enters the cart row only, with the same column in A and Z).

    Parameters
    ----------
    columns : ndarray, shape (k, w)
        Each candidate's column of the cart row, one entry per window.
    """
    W = A / row_std[None, :, None]
    V = Z / row_std[None, :, None]
    r = rhs / row_std[None, :]
    c = columns / row_std[0]
    p, k = W.shape[2], c.shape[0]
    H = np.zeros((k, p + 1, p + 1))
    H[:, :p, :p] = np.einsum("kri,krj->ij", V, W) + np.diag(1.0 / prior_std ** 2)
    H[:, :p, p] = c @ V[:, 0, :]
    H[:, p, :p] = c @ W[:, 0, :]
    H[:, p, p] = np.einsum("kw,kw->k", c, c) + 1.0 / pulse_std ** 2
    g = np.zeros((k, p + 1))
    g[:, :p] = np.einsum("kri,kr->i", V, r) + prior_mean / prior_std ** 2
    g[:, p] = c @ r[:, 0]
    est = np.linalg.solve(H, g[:, :, None])[:, :, 0]
    weighted = r[None] - np.einsum("kri,ci->ckr", W, est[:, :p])
    weighted[:, :, 0] -= c * est[:, p:]
    mean = np.append(prior_mean, 0.0)
    std = np.append(prior_std, pulse_std)
    return (np.sum(weighted ** 2, axis=(1, 2))
            + np.sum(((est - mean) / std) ** 2, axis=1))


def identify_lumped(states, forces, dt: float, prior: PendulumParams, *, window: int = 20,
                    stride: int = 4, prior_relative_std: float = 0.3,
                    coulomb_prior_std: float = 2.0, instruments=None,
                    pulse_duration: float | None = None,
                    pulse_prior_std: float = 20.0) -> IdentificationResult:
    """Estimate the lumped parameters from sampled states and the held forces.

    Parameters
    ----------
    states : ndarray, shape (m+1, 2(N+1))
        Measured (or estimated) states at the sample times k dt, k = 0..m.
    forces : ndarray, shape (m,)
        Force held on the cart over each interval [k dt, (k+1) dt) (N).
    dt : float
        Sample period (s).
    prior : PendulumParams
        The nominal model: the prior mean, N and g.
    window : int
        Intervals per window, even (Simpson's rule). The equations hold over
        any window; short ones keep the quadrature accurate, long ones average
        more noise.
    stride : int
        Samples between the starts of consecutive windows.
    prior_relative_std : float
        Prior standard deviation of each lumped parameter relative to its
        nominal value; for the joint dampings, relative to the largest of them, or to
        :data:`DAMPING_FLOOR` of the pendulum's damping unit where that is larger.
    coulomb_prior_std : float
        Prior standard deviation of the cart's Coulomb friction (N), mean zero.
    instruments : ndarray, shape (m+1, 2(N+1)), optional
        Noise-free states close to the measured ones (e.g. the reference the
        controller tracks). Their regressors serve as instrumental variables:
        noise in the measured regressors then no longer biases theta towards
        zero, as it does in plain least squares.
    pulse_duration : float, optional
        Also fit one force pulse of this duration (s) on the cart, of unknown
        force and start: somebody pushing the rig during the record. Unmodelled,
        a 15 N push of 50 ms in a 0.5 s record can put the identified masses 20%
        off. Every start on the sample grid is tried (the pulse may overhang
        either end of the record), and the fit with the smallest objective
        (weighted residuals and prior) is kept. A record without a push gets a
        small pulse that fits noise, which the prior keeps small. None (the
        default) fits none.
    pulse_prior_std : float
        Prior standard deviation of the pulse's force (N), mean zero.

    Returns
    -------
    IdentificationResult

    Raises
    ------
    ValueError
        For inconsistent shapes, non-finite data, or too few samples for one window.
    """
    forces = np.asarray(forces, float).reshape(1, -1)
    return identify_lumped_candidates(
        states, forces, dt, prior, window=window, stride=stride,
        prior_relative_std=prior_relative_std, coulomb_prior_std=coulomb_prior_std,
        instruments=instruments, pulse_duration=pulse_duration,
        pulse_prior_std=pulse_prior_std)[0]


def identify_lumped_candidates(states, forces, dt: float, prior: PendulumParams, *,
                               window: int = 20, stride: int = 4,
                               prior_relative_std: float = 0.3, coulomb_prior_std: float = 2.0,
                               instruments=None, pulse_duration: float | None = None,
                               pulse_prior_std: float = 20.0) -> list:
    """:func:`identify_lumped` of one record of states for each of several force records.

    The regressors and window equations of the states (and the instruments) are built once
    and serve every force record, so that trying c candidate actuator delays costs far less
    than c identifications. Each result is the one :func:`identify_lumped` gives for its
    force record, to the last bit.

    Parameters
    ----------
    states : ndarray, shape (m+1, 2(N+1))
        As :func:`identify_lumped`'s.
    forces : ndarray, shape (c, m)
        c candidate records of the force held on the cart over each interval (N).
    dt, prior, window, stride, prior_relative_std, coulomb_prior_std
        As :func:`identify_lumped`'s.
    instruments, pulse_duration, pulse_prior_std
        As :func:`identify_lumped`'s.

    Returns
    -------
    list of IdentificationResult
        One per force record, in order.

    Raises
    ------
    ValueError
        For inconsistent shapes, non-finite data, or too few samples for one window.
    """
    states = np.asarray(states, float)
    forces = np.asarray(forces, float)
    n = prior.n_links
    nq = n + 1
    if states.ndim != 2 or states.shape[1] != 2 * nq:
        raise ValueError(f"states must have shape (m+1, {2 * nq}), got {states.shape}")
    if forces.ndim != 2 or forces.shape[0] < 1:
        raise ValueError(f"forces must have shape (c, m) with c >= 1, got {forces.shape}")
    m = forces.shape[1]
    if states.shape[0] != m + 1:
        raise ValueError(f"states must have one more sample than forces, got {states.shape[0]} and {m}")
    if not (np.all(np.isfinite(states)) and np.all(np.isfinite(forces))):
        raise ValueError("states and forces must be finite")
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be a positive number of seconds, got {dt}")
    window, stride = int(window), int(stride)
    if window < 2 or stride < 1:
        raise ValueError(f"window must be >= 2 and stride >= 1, got {window} and {stride}")
    if m < window:
        raise ValueError(f"{m} intervals are fewer than one window of {window}")

    if window % 2:
        raise ValueError(f"window must be an even number of samples (Simpson's rule), got {window}")
    reg = momentum_regressor(n, float(prior.gravity))
    A = _window_matrix(reg, states, dt, window, stride)
    if instruments is None:
        Z = A
    else:
        instruments = np.asarray(instruments, float)
        if instruments.shape != states.shape or not np.all(np.isfinite(instruments)):
            raise ValueError(f"instruments must be finite with the shape of states {states.shape}, "
                             f"got {instruments.shape}")
        Z = _window_matrix(reg, instruments, dt, window, stride)
    if pulse_duration is not None:
        if not (np.isfinite(pulse_duration) and pulse_duration > 0):
            raise ValueError(f"pulse_duration must be a positive time (s), got {pulse_duration}")
        if not (np.isfinite(pulse_prior_std) and pulse_prior_std > 0):
            raise ValueError(f"pulse_prior_std must be a positive force (N), got {pulse_prior_std}")

    theta0 = lumped_parameters(prior)
    scale = np.abs(theta0)
    damping_idx = [i for i, name in enumerate(reg.names) if name.startswith("c")]
    unit = pendulum_scales(prior)
    floor = max(np.max(scale[damping_idx]), DAMPING_FLOOR * unit.moment / unit.rate)
    scale[damping_idx] = np.maximum(scale[damping_idx], floor)
    prior_mean = np.append(theta0, 0.0)
    prior_std = np.append(prior_relative_std * scale, coulomb_prior_std)
    pulses = None
    if pulse_duration is not None:
        # Every start's column of the cart row: the pulse's force times the window weights.
        steps = max(1, int(round(pulse_duration / dt)))
        force_map = _force_map(m, dt, window, stride)
        cumulative = np.concatenate([np.zeros((A.shape[0], 1)), np.cumsum(force_map, axis=1)],
                                    axis=1)
        firsts = np.arange(1 - steps, m)
        columns = (cumulative[:, np.minimum(firsts + steps, m)]
                   - cumulative[:, np.maximum(firsts, 0)]).T
        keep = np.any(columns != 0, axis=1)
        pulses = (steps, firsts[keep], columns[keep])
    fit = dict(A=A, Z=Z, dt=dt, prior_mean=prior_mean, prior_std=prior_std,
               pulse_prior_std=pulse_prior_std, pulses=pulses, names=reg.names)
    return [_fit_forces(_window_forces(f, n, dt, window, stride), **fit) for f in forces]


def _fit_forces(rhs, *, A, Z, dt, prior_mean, prior_std, pulse_prior_std, pulses, names):
    """The identification from the window equations A (instruments Z) = rhs of one force
    record; ``pulses`` (steps, first samples, columns) the candidate pushes, or None."""
    nq, nt = A.shape[1], len(names)

    def solve(row_std, pulse=None, covariance=False):
        """The weighted MAP estimate, the residuals and (asked for) the estimate's covariance."""
        W = A / row_std[None, :, None]
        V = Z / row_std[None, :, None]
        r = rhs / row_std[None, :]
        mean, std = prior_mean, prior_std
        if pulse is not None:
            # The pulse enters the cart row only, and its column is the same for A and Z.
            column = np.zeros((A.shape[0], nq, 1))
            column[:, 0, 0] = pulse / row_std[0]
            W, V = np.concatenate([W, column], axis=2), np.concatenate([V, column], axis=2)
            mean, std = np.append(mean, 0.0), np.append(std, pulse_prior_std)
        precision = np.diag(1.0 / std ** 2)
        H = np.einsum("kri,krj->ij", V, W) + precision
        g = np.einsum("kri,kr->i", V, r) + mean / std ** 2
        est = np.linalg.solve(H, g)
        res = (r - np.einsum("kri,i->kr", W, est)) * row_std[None, :]
        if not covariance:
            return est, res
        H_inv = np.linalg.inv(H)
        return est, res, H_inv @ (np.einsum("kri,krj->ij", V, V) + precision) @ H_inv.T

    # Rows have different units (N s, N m s); weight each by its own residual scatter.
    est, res = solve(np.ones(nq))
    row_std = np.maximum(np.sqrt(np.mean(res ** 2, axis=0)), 1e-9)
    pulse, pulse_column = None, None
    if pulses is not None:
        steps, firsts, columns = pulses
        objectives = _pulse_objectives(A, Z, rhs, row_std, prior_mean, prior_std, columns,
                                       pulse_prior_std)
        best = int(np.argmin(objectives))
        start, pulse_column = int(firsts[best]), columns[best]
        # The pulse inflated the cart row's scatter: weigh the rows again without it.
        _, res = solve(row_std, pulse_column)
        row_std = np.maximum(np.sqrt(np.mean(res ** 2, axis=0)), 1e-9)
    est, res, covariance = solve(row_std, pulse_column, covariance=True)
    row_std = np.maximum(np.sqrt(np.mean(res ** 2, axis=0)), 1e-9)
    std = np.sqrt(np.diag(covariance))
    if pulse_column is not None:
        # Its column sits with the unknowns on the left, opposite the applied force.
        pulse = (-float(est[nt + 1]), start * dt, (start + steps) * dt)
    return IdentificationResult(theta=est[:nt], theta_std=std[:nt], cart_coulomb=float(est[nt]),
                                names=list(names), windows=int(A.shape[0]),
                                residual_rms=row_std, pulse=pulse)
