"""Safe model files: round trips, and files that are not ours never execute code."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from netgen import network_spec, random_network

import dbn
from dbn.errors import ModelFileError


class _Boom:
    def __reduce__(self):
        import os

        return (os.system, ("touch PWNED",))


def test_bayesian_network_round_trip(tmp_path):
    cpds = random_network(np.random.default_rng(0), 40, max_card=4)
    bn = dbn.load(network_spec(cpds))
    bn.save(tmp_path / "bn.npz")
    back = dbn.load_model(tmp_path / "bn.npz")
    for c in cpds:
        np.testing.assert_array_equal(back.cpds[c.child].table, bn.cpds[c.child].table)
    assert back.marginals({}).keys() == bn.marginals({}).keys()


def test_dbn_round_trip_with_gaussians(tmp_path):
    from test_spec import GOOD

    model = dbn.load(GOOD)
    model.save(tmp_path / "m.npz")
    back = dbn.load_model(tmp_path / "m.npz")
    seq = {"Umbrella": [1, 0, 1], "Reading": np.array([[0.1, 0.2], [np.nan, 1.0], [2.0, 2.0]])}
    assert back.log_probability(seq) == model.log_probability(seq)
    assert back.to_spec() == model.to_spec()


def test_pickle_is_refused_and_never_executed(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    evil = tmp_path / "model.npz"
    evil.write_bytes(pickle.dumps(_Boom()))
    with pytest.raises(ModelFileError, match="not a model file"):
        dbn.load_model(evil)
    # an npz holding an object array (which only unpickling could read)
    np.savez(tmp_path / "obj.npz", __header__=np.array([_Boom()], dtype=object))
    with pytest.raises(ModelFileError):
        dbn.load_model(tmp_path / "obj.npz")
    assert not (tmp_path / "PWNED").exists()


def test_corrupted_and_foreign_files(tmp_path):
    good = tmp_path / "good.npz"
    dbn.load(network_spec(random_network(np.random.default_rng(1), 3))).save(good)
    data = good.read_bytes()
    cut = tmp_path / "cut.npz"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelFileError):
        dbn.load_model(cut)
    np.savez(tmp_path / "foreign.npz", x=np.arange(3))
    with pytest.raises(ModelFileError, match="no header"):
        dbn.load_model(tmp_path / "foreign.npz")
    with pytest.raises(ModelFileError, match="not found"):
        dbn.load_model(tmp_path / "missing.npz")


def test_failed_save_leaves_the_old_file(tmp_path, monkeypatch):
    target = tmp_path / "m.npz"
    bn = dbn.load(network_spec(random_network(np.random.default_rng(2), 3)))
    bn.save(target)
    before = target.read_bytes()

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez_compressed", broken)
    with pytest.raises(OSError):
        bn.save(target)
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["m.npz"]
