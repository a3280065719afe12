"""The Trajectory result object: interpolation, clamping, files and their errors."""

import json
import zipfile

import numpy as np
import pytest

from controllers.errors import TrajectoryFileError
from controllers.optimal.trajectory import Trajectory
from dip_env.model import ChainDynamics, PendulumParams


def _toy(params=None, costate=True):
    """A smooth exact trajectory: x_i(t) = sin(k t) with exact derivatives."""
    params = params or PendulumParams()
    n = params.n_state
    t = np.linspace(0.0, 2.0, 41)
    k = np.arange(1, n + 1)[None, :] * 0.3
    x = np.sin(k * t[:, None])
    x_dot = k * np.cos(k * t[:, None])
    lam = np.cos(k * t[:, None])
    return Trajectory(t=t, x=x, x_dot=x_dot, u=np.sin(t), params=params, tf=2.0, cost=1.25,
                      max_residual=1e-7, method="indirect",
                      costate=lam if costate else None,
                      costate_dot=-k * np.sin(k * t[:, None]) if costate else None,
                      settings={"tol": 1e-6, "n": np.int64(3)}, extra={"p": np.arange(2.0)})


def test_interpolation_shapes_accuracy_and_clamping():
    tr = _toy()
    n = tr.params.n_state
    k = np.arange(1, n + 1) * 0.3
    assert tr.state(0.73).shape == (n,)
    assert tr.state(np.array([0.1, 0.2])).shape == (2, n)
    np.testing.assert_allclose(tr.state(0.73), np.sin(k * 0.73), atol=1e-6)
    np.testing.assert_allclose(tr.costate_at(1.31), np.cos(k * 1.31), atol=1e-6)
    assert tr.control(0.5) == pytest.approx(np.sin(0.5), abs=1e-5)
    np.testing.assert_allclose(tr.state(-1.0), tr.x[0])
    np.testing.assert_allclose(tr.state(5.0), tr.x[-1])
    assert tr.control(9.0) == pytest.approx(tr.u[-1])


def test_no_costate_is_an_error():
    with pytest.raises(ValueError, match="no costate"):
        _toy(costate=False).costate_at(0.5)


def test_save_load_round_trip(tmp_path):
    tr = _toy()
    path = tr.save(tmp_path / "traj")
    assert path.endswith(".npz")
    back = Trajectory.load(path, params=PendulumParams())
    t = np.linspace(-0.1, 2.1, 37)
    np.testing.assert_array_equal(back.state(t), tr.state(t))
    np.testing.assert_array_equal(back.costate_at(t), tr.costate_at(t))
    np.testing.assert_array_equal(back.control(t), tr.control(t))
    assert (back.cost, back.tf, back.method, back.params) == (tr.cost, tr.tf, tr.method, tr.params)
    assert back.settings == {"tol": 1e-6, "n": 3} and back.extra == {"p": [0.0, 1.0]}


def test_without_x_dot_uses_the_dynamics():
    params = PendulumParams()
    dyn = ChainDynamics(params)
    t = np.linspace(0.0, 1.0, 5)
    x = np.tile(dyn.hanging_state, (5, 1))
    tr = Trajectory(t=t, x=x, u=np.zeros(5), params=params, tf=1.0, cost=0.0,
                    max_residual=0.0, method="direct")
    np.testing.assert_allclose(tr.x_dot, 0.0, atol=1e-12)


def test_corrupt_and_truncated_files(tmp_path):
    path = _toy().save(tmp_path / "ok.npz")
    data = open(path, "rb").read()
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(data[: len(data) // 2])
    with pytest.raises(TrajectoryFileError, match="corrupt or truncated"):
        Trajectory.load(truncated)
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip at all")
    with pytest.raises(TrajectoryFileError):
        Trajectory.load(garbage)
    with pytest.raises(FileNotFoundError):
        Trajectory.load(tmp_path / "missing.npz")


def _rewrite(src, dst, **changes):
    with np.load(src) as data:
        arrays = {k: data[k] for k in data.files}
    for key, value in changes.items():
        if value is None:
            arrays.pop(key)
        else:
            arrays[key] = value
    np.savez(dst, **arrays)
    return dst


def test_missing_keys_bad_shapes_nans_and_metadata(tmp_path):
    path = _toy().save(tmp_path / "ok.npz")
    with pytest.raises(TrajectoryFileError, match="missing keys.*'u'"):
        Trajectory.load(_rewrite(path, tmp_path / "a.npz", u=None))
    with pytest.raises(TrajectoryFileError, match="x must have shape"):
        Trajectory.load(_rewrite(path, tmp_path / "b.npz", x=np.zeros((41, 5))))
    bad = np.load(path)["x"].copy()
    bad[3, 2] = np.nan
    with pytest.raises(TrajectoryFileError, match="NaN"):
        Trajectory.load(_rewrite(path, tmp_path / "c.npz", x=bad))
    with pytest.raises(TrajectoryFileError, match="JSON"):
        Trajectory.load(_rewrite(path, tmp_path / "d.npz", metadata=np.array("{oops")))
    meta = json.loads(str(np.load(path)["metadata"]))
    meta["format_version"] = 99
    with pytest.raises(TrajectoryFileError, match="format_version"):
        Trajectory.load(_rewrite(path, tmp_path / "e.npz", metadata=np.array(json.dumps(meta))))
    meta["format_version"] = 1
    del meta["tf"]
    with pytest.raises(TrajectoryFileError, match="tf"):
        Trajectory.load(_rewrite(path, tmp_path / "f.npz", metadata=np.array(json.dumps(meta))))
    assert zipfile.is_zipfile(path)


def test_other_model_is_rejected_naming_the_fields(tmp_path):
    path = _toy().save(tmp_path / "ok.npz")
    other = PendulumParams().scaled(m1=1.1, M=0.9)
    with pytest.raises(ValueError, match="cart_mass.*link_masses") as info:
        Trajectory.load(path, params=other)
    assert not isinstance(info.value, TrajectoryFileError)


def test_constructor_validation():
    tr = _toy()
    with pytest.raises(ValueError, match="strictly increasing"):
        Trajectory(t=tr.t[::-1], x=tr.x, u=tr.u, params=tr.params, tf=2.0, cost=0, max_residual=0,
                   method="x")
    with pytest.raises(ValueError, match="u must have shape"):
        Trajectory(t=tr.t, x=tr.x, u=tr.u[:-1], params=tr.params, tf=2.0, cost=0, max_residual=0,
                   method="x")
    with pytest.raises(TypeError, match="PendulumParams"):
        Trajectory(t=tr.t, x=tr.x, u=tr.u, params={}, tf=2.0, cost=0, max_residual=0, method="x")
