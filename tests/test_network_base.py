"""The static and dynamic networks' shared base (dbn._base): the same checks and the
same spec round trip for both."""

from __future__ import annotations

from pathlib import Path

import pytest

import dbn
from dbn._base import NetworkBase
from dbn.errors import SpecError
from dbn.readwrite import read_bif
from tests.test_chain_reachable import _grammar_spec


def _static_spec() -> dict:
    return read_bif(Path(__file__).parent / "data" / "bif" / "asia.bif")


@pytest.mark.parametrize("make", [_static_spec, _grammar_spec])
def test_round_trip_and_checks_are_shared(make, tmp_path):
    spec = make()
    net = dbn.load(spec)
    assert isinstance(net, NetworkBase)
    again = dbn.load(net.to_spec())
    assert again.to_spec() == net.to_spec()
    net.save(tmp_path / "m.npz")
    assert dbn.load_model(tmp_path / "m.npz").to_spec() == net.to_spec()
    bad = net.to_spec()
    first = next(iter(bad["nodes"]))
    bad["nodes"][first]["parents"] = ["nowhere"]
    with pytest.raises(SpecError, match="nowhere"):
        dbn.load(bad)
