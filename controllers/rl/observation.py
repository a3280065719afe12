"""What a policy observes: the environment's observation, or encoder readings only.

Two observation kinds (:data:`OBSERVATIONS`), recorded as ``env.observation`` in a
policy's ``rl_config.json``:

``"env"``
    The environment's observation as it is, ``[x, sin th_1..N, cos th_1..N, x',
    th_1'..th_N']`` (3N+2 entries): the kind of the nominal policy, and of every
    configuration that does not name one.
``"encoders"``
    What a rig without rate sensors gives a policy that decides every
    ``decision_period`` seconds: the encoder positions ``[x, sin th_1..N, cos
    th_1..N]`` (noisy and quantised as the environment measures them), the rates
    as backward differences of those readings over one decision period (0 at the
    first decision of an episode), and the policy's previous action in [-1, 1]
    (0 at the first decision), which stands for the force still in the delay and
    motor lag: 3N+3 entries. The environment's rate entries are never read, so
    whether the rig has rate sensors, and how noisy they are, makes no difference.

:class:`EncoderObserver` builds the ``"encoders"`` observation. The training
environment (:class:`controllers.rl.training_env.RigFamilyTrainingEnv`) and the
benchmark controller (:class:`controllers.rl.policy.PolicyController`) both use
it, on the same environment observations at the same decision times, so the
policy sees in the benchmark exactly what it saw in training.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["OBSERVATIONS", "EncoderObserver", "observation_dim"]

#: The observation kinds a policy may be trained on.
OBSERVATIONS = ("env", "encoders")


def observation_dim(kind: str, n_links: int) -> int:
    """Length of a policy's observation of ``kind`` for an N-link pendulum.

    Parameters
    ----------
    kind : {"env", "encoders"}
    n_links : int
        N.

    Returns
    -------
    int
        3N+2 for ``"env"``, 3N+3 for ``"encoders"``.

    Raises
    ------
    ValueError
        For an unknown kind.
    """
    if kind not in OBSERVATIONS:
        raise ValueError(f"observation must be one of {OBSERVATIONS}, got {kind!r}")
    return 3 * int(n_links) + (2 if kind == "env" else 3)


class EncoderObserver:
    """The ``"encoders"`` observation from successive environment observations.

    Call :meth:`observe` once per decision, with the environment observation of
    that instant and the action the policy commanded at the previous decision;
    :meth:`reset` at the start of every episode.

    Parameters
    ----------
    n_links : int
        N, the number of links.
    decision_period : float
        Time between two calls of :meth:`observe` (s); the differenced rates
        divide by it.
    """

    def __init__(self, n_links: int, decision_period: float):
        if isinstance(n_links, bool) or not isinstance(n_links, int) or n_links < 1:
            raise ValueError(f"n_links must be a positive integer, got {n_links!r}")
        if not (isinstance(decision_period, (int, float)) and math.isfinite(decision_period)
                and decision_period > 0):
            raise ValueError(f"decision_period must be a positive number of seconds, "
                             f"got {decision_period!r}")
        self.n_links = int(n_links)
        self.decision_period = float(decision_period)
        self.reset()

    def reset(self) -> None:
        """Forget the previous reading: the next rates are 0."""
        self._last = None

    def observe(self, env_observation, previous_action: float) -> np.ndarray:
        """The policy's observation at one decision.

        Parameters
        ----------
        env_observation : array_like, shape (3N+2,)
            ``DIPSwingUp-v0``'s observation; only its position entries
            ``[x, sin th_1..N, cos th_1..N]`` are read.
        previous_action : float
            The action commanded at the previous decision, in [-1, 1] (0 at the first).

        Returns
        -------
        ndarray, shape (3N+3,)
            ``[x, sin th_1..N, cos th_1..N, x', th_1'..th_N', previous_action]``
            with the rates (m/s, rad/s) differenced over one decision period.

        Raises
        ------
        ValueError
            For an observation of another length.
        """
        n = self.n_links
        obs = np.asarray(env_observation, float)
        if obs.shape != (3 * n + 2,):
            raise ValueError(f"environment observation must have shape ({3 * n + 2},) for "
                             f"{n} links, got {obs.shape}")
        positions = np.concatenate((obs[:1], np.arctan2(obs[1:1 + n], obs[1 + n:1 + 2 * n])))
        if self._last is None:
            rates = np.zeros(n + 1)
        else:
            step = positions - self._last
            # Angles come back in (-pi, pi]: a link crossing pi must not read as a 2 pi jump.
            step[1:] = (step[1:] + np.pi) % (2.0 * np.pi) - np.pi
            rates = step / self.decision_period
        self._last = positions
        return np.concatenate((obs[:1 + 2 * n], rates, [float(previous_action)]))
