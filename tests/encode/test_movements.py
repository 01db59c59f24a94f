"""Encoders remember which action each movement id meant, and refuse another one."""

from __future__ import annotations

import pytest

from tacticli.encode import PairPCA, encoder_from_dict
from tacticli.errors import InputError
from tacticli.sim import simulate_cyskin, sinusoid_grid


def _trials(Ax: tuple[float, ...], seed: int):
    grid = sinusoid_grid(Ax=Ax, Ay=(0.0,))  # movement ids a0, a1 whatever the amplitudes
    return list(simulate_cyskin(movements=grid, morphologies=("0mm",), repeats=2, seed=seed))


def test_same_movement_id_for_another_action_is_refused():
    enc = PairPCA(n_components=2).fit(_trials((-2.5, 2.5), seed=0))
    assert sorted(enc.movements_) == ["a0@0mm", "a1@0mm"]
    assert len(enc.transform(_trials((-2.5, 2.5), seed=1))) == 32  # new touches, same actions
    other = _trials((-1.0, 1.0), seed=1)  # Scimeca's second session: same ids, other actions
    with pytest.raises(InputError, match=r"a0@0mm.*-1\.0.*-2\.5") as e:
        enc.transform(other)
    assert e.value.field == "movement" and "\n" not in str(e.value)
    saved = enc.to_dict()
    with pytest.raises(InputError, match="a0@0mm"):
        encoder_from_dict(saved).transform(other)  # the check travels with the saved encoder
    del saved["movements"]  # saved before movements were recorded: no check, as before
    assert len(encoder_from_dict(saved).transform(other)) == 32


def test_a_table_fitted_encoder_has_nothing_to_check():
    table = PairPCA(n_components=2).fit_transform(_trials((-2.5, 2.5), seed=0))
    enc = PairPCA(n_components=1).fit(table)
    assert enc.movements_ == {}
    assert len(enc.transform(table)) == 32
