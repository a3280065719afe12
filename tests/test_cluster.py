"""Trials on a Dask cluster equal the local run (needs the ``cluster`` extra)."""

import dataclasses
import sys

import numpy as np
import pytest

from dip_swingup.catalog import make_controller
from dip_env.bench import run_trials, validate_scenario


def _fields(results):
    return np.array([dataclasses.astuple(r) for r in results], float)


@pytest.fixture(scope="module")
def client():
    distributed = pytest.importorskip(
        "distributed", reason='dask[distributed] is not installed (pip install ".[cluster]")')
    # Worker threads in this process: worker processes would re-import the test module.
    # Two single-threaded workers still run tasks concurrently, on their own copies.
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                                  protocol="tcp", dashboard_address=None) as cluster:
        with distributed.Client(cluster) as c:
            yield c


@pytest.fixture(scope="module")
def short(nominal):
    return validate_scenario({**nominal, "name": "short", "hold_seconds": 0.5, "success_window": 0.5,
                              "param_spread": 0.05, "position_noise": 0.001, "velocity_noise": 0.02,
                              "action_noise": 1.0, "delay": 0.005})


def test_cluster_results_equal_the_local_run_in_trial_order(client, short):
    from dip_env.bench import run_many

    tvlqr, kf = make_controller("tvlqr", short), make_controller("tvlqr-kf", short)
    ticks = []
    # A string address goes through connect(); chunks of 2 make two tasks.
    remote = run_trials(tvlqr, short, trials=4, seed=3, scheduler=client.scheduler.address,
                        chunk_size=2, progress=ticks.append)
    assert ticks == [2, 2]
    local = run_trials(tvlqr, short, trials=4, seed=3)
    assert np.array_equal(_fields(remote), _fields(local), equal_nan=True)
    both = run_many([(tvlqr, short), (kf, short)], trials=2, seed=3, scheduler=client,
                    chunk_size=1)
    assert np.array_equal(_fields(both[0]), _fields(local[:2]), equal_nan=True)
    assert np.array_equal(_fields(both[1]), _fields(run_trials(kf, short, trials=2, seed=3)),
                          equal_nan=True)
    # The default chunks: the cluster's two worker threads share the trials.
    assert np.array_equal(_fields(run_trials(tvlqr, short, trials=4, seed=3, scheduler=client)),
                          _fields(local), equal_nan=True)


def test_cluster_bad_input_is_refused(client, short):
    from dip_env.bench import connect

    tvlqr = make_controller("tvlqr", short)
    with pytest.raises(ValueError, match="trials must be a positive integer"):
        run_trials(tvlqr, short, trials=0, scheduler=client)
    with pytest.raises(ValueError, match="chunk_size"):
        run_trials(tvlqr, short, trials=2, scheduler=client, chunk_size=0)
    with pytest.raises(ValueError, match="address like"):
        connect(8786)
    with pytest.raises(ConnectionError, match="no Dask scheduler answered"):
        connect("tcp://127.0.0.1:9", timeout=0.5)


def test_missing_dask_names_the_extra(monkeypatch):
    from dip_env.bench import connect

    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(ImportError, match=r"dip-swingup\[cluster\]"):
        connect("tcp://127.0.0.1:8786")


def test_robustness_command_on_a_cluster_writes_the_local_results(client, tmp_path, capsys):
    import json

    from dip_env.bench import SUMMARY_KEYS
    from dip_swingup.cli import main

    base = ["robustness", "--scenario", "realistic", "--trials", "3", "--controllers",
            "tvlqr,tvlqr-kf"]
    remote, local = tmp_path / "remote.json", tmp_path / "local.json"
    assert main(base + ["--scheduler", client.scheduler.address, "--json", str(remote)]) == 0
    assert main(base + ["--jobs", "1", "--json", str(local)]) == 0
    a, b = (json.loads(p.read_text())["controllers"] for p in (remote, local))
    for name in ("tvlqr", "tvlqr-kf"):
        # Everything but the machine-speed timing is the local run's.
        assert {k: a[name][k] for k in SUMMARY_KEYS} == {k: b[name][k] for k in SUMMARY_KEYS}
    capsys.readouterr()
    assert main(base + ["--scheduler", "tcp://127.0.0.1:9", "--trials", "1"]) == 2
    err = capsys.readouterr().err
    assert "no Dask scheduler answered" in err.splitlines()[-1]
