"""Robustness trials on a Dask distributed cluster (the optional ``cluster`` extra).

The trials of a run are cut into chunks; each chunk is one Dask task that runs
:func:`dip_env.batch.run_chunk` on a worker (in lockstep for a batching
controller). The results are gathered in trial order and are those of a local
run, trial for trial: every random draw is fixed by the run seed and the trial
index, never by the worker or the order in which tasks finish. (Bit-for-bit
equality across machines also needs the same NumPy, MuJoCo and BLAS builds and
CPUs of the same kind, as any floating-point computation; a cluster of one
image on one instance type has them.)

Start a scheduler and workers (``pip install "dip-swingup[cluster]"`` on every
machine)::

    dask scheduler --port 8786                                   # on one machine
    dask worker tcp://HOST:8786 --nworkers auto --nthreads 1     # on each machine

One single-threaded worker process per core: a rollout is Python and MuJoCo
calls, and threads in one process would share one interpreter lock. On a batch
system, ``dask_jobqueue`` (SLURMCluster, PBSCluster, ...) starts the workers as
jobs and gives the scheduler address.

Use :func:`connect` once and pass the client to :func:`run_trials_on_cluster` or,
to keep the whole cluster busy through a sweep, submit every (controller,
scenario) pair at once with :func:`run_many_on_cluster`.
"""

from __future__ import annotations

import copy
from typing import Callable, Sequence

import numpy as np

__all__ = ["connect", "run_trials_on_cluster", "run_many_on_cluster"]

_INSTALL_HINT = 'the Dask cluster needs the "cluster" extra: pip install "dip-swingup[cluster]"'


def _distributed():
    try:
        import distributed
    except ImportError as exc:
        raise ImportError(f"{_INSTALL_HINT} ({exc})") from exc
    return distributed


def connect(scheduler, *, timeout: float = 10.0):
    """A ``distributed.Client`` for a scheduler address, or the client given.

    Parameters
    ----------
    scheduler : str or distributed.Client
        Address such as ``"tcp://HOST:8786"``, or a connected client.
    timeout : float
        Seconds to wait for the scheduler.

    Raises
    ------
    ImportError
        Without dask[distributed] (the ``cluster`` extra).
    ValueError
        If ``scheduler`` is neither an address string nor a client.
    ConnectionError
        If no scheduler answers at the address within ``timeout``.
    """
    distributed = _distributed()
    if isinstance(scheduler, distributed.Client):
        return scheduler
    if not isinstance(scheduler, str) or not scheduler.strip():
        raise ValueError(f"scheduler must be an address like 'tcp://HOST:8786' or a "
                         f"distributed.Client, got {scheduler!r}")
    try:
        return distributed.Client(scheduler.strip(), timeout=timeout)
    except (OSError, TimeoutError) as exc:
        raise ConnectionError(f"no Dask scheduler answered at {scheduler!r} within {timeout} s "
                              f"({exc}); start one with 'dask scheduler'") from exc


def _run_chunk_task(controller, scenario, seed, trials, batch_size):
    from dip_env.batch import run_chunk

    # A worker may run several tasks at once on the one copy of the controller it
    # received; controllers keep per-episode state, so each task gets its own.
    return run_chunk(copy.deepcopy(controller), scenario, seed, trials, batch_size=batch_size)


def _chunks(trials: int, chunk_size: int):
    return [c.tolist() for c in np.array_split(np.arange(trials), -(-trials // chunk_size))]


def run_many_on_cluster(jobs: Sequence[tuple[object, dict]], *, trials: int, scheduler, seed: int = 0,
                        chunk_size: int | None = None,
                        progress: Callable[[int], object] | None = None) -> list[list]:
    """The trials of several (controller, scenario) pairs, all submitted at once.

    Parameters
    ----------
    jobs : sequence of (controller, scenario)
        Each controller with a validated scenario.
    trials : int
        Trials per pair: 0 .. trials-1, seeded as in
        :func:`dip_env.robustness.run_trials`.
    scheduler : str or distributed.Client
        See :func:`connect`; a client made here from an address is closed at the end.
    seed : int
        Run seed.
    chunk_size : int, optional
        Trials per task; default :data:`dip_env.batch.DEFAULT_BATCH_SIZE`, one
        lockstep batch.
    progress : callable, optional
        Called with the number of trials of every task as it finishes (any order).

    Returns
    -------
    list of list of TrialResult
        One list per pair, in trial order; identical to ``run_trials`` run locally.
    """
    from dip_env.batch import DEFAULT_BATCH_SIZE

    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise ValueError(f"trials must be a positive integer, got {trials!r}")
    chunk_size = DEFAULT_BATCH_SIZE if chunk_size is None else chunk_size
    if isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1:
        raise ValueError(f"chunk_size must be a positive integer, got {chunk_size!r}")
    jobs = list(jobs)
    distributed = _distributed()
    client = connect(scheduler)
    try:
        tasks = []  # (job index, future), in job then trial order
        for j, (controller, scenario) in enumerate(jobs):
            # Sent once, not once per task; content-hashed, so that the many equal
            # controllers of a sweep (one per level) go over the wire once.
            [shared] = client.scatter([controller], hash=True)
            for chunk in _chunks(trials, chunk_size):
                tasks.append((j, client.submit(_run_chunk_task, shared, scenario, seed, chunk,
                                               chunk_size, pure=False)))
        if progress:
            for future in distributed.as_completed([f for _, f in tasks]):
                if future.status == "finished":
                    progress(len(future.result()))
        results = client.gather([f for _, f in tasks])
    finally:
        if client is not scheduler:
            client.close()
    out = [[] for _ in jobs]
    for (j, _), part in zip(tasks, results):
        out[j].extend(part)
    return out


def run_trials_on_cluster(controller, scenario: dict, *, trials: int, scheduler, seed: int = 0,
                          chunk_size: int | None = None,
                          progress: Callable[[int], object] | None = None) -> list:
    """:func:`dip_env.robustness.run_trials` on a Dask cluster: same arguments, same results.

    See :func:`run_many_on_cluster` for ``scheduler``, ``chunk_size`` and ``progress``.
    """
    return run_many_on_cluster([(controller, scenario)], trials=trials, scheduler=scheduler, seed=seed,
                               chunk_size=chunk_size, progress=progress)[0]
