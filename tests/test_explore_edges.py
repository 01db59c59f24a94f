"""Edges of tacticli.explore that mutation testing found unpinned (issue 19 part 6;
``bash tests/mutation.sh tacticli/explore.py``): Scimeca's printed eq. 8 term by term, the
per-second benefit on per-pair priors and its refusals, the range of the biased benefit, and the
field each input error names."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import tacticli.explore as ex
from tacticli.errors import InputError
from tacticli.explore import (
    benefit_per_second,
    bhattacharyya_coefficient,
    biased_benefit,
    choose_pair,
    confusion_matrix,
    expected_information_gain,
    rank,
    scimeca_eq8,
    unbiased_benefit,
)
from tests.gaussians import bc_loop, random_spd
from tests.test_explore import _three_pair_beliefs


@settings(max_examples=40, deadline=None)
@given(
    mi=st.floats(-3, 3),
    mj=st.floats(-3, 3),
    vi=st.floats(0.1, 5),
    vj=st.floats(0.1, 5),
)
def test_scimeca_eq8_is_the_printed_formula(mi, mj, vi, vj):
    # eq. 8 as printed, on scalars: sqrt(2 v_i v_j / (v_i + v_j)) exp(-dm^2 / 4(v_i + v_j))
    printed = math.sqrt(2 * vi * vj / (vi + vj)) * math.exp(-((mi - mj) ** 2) / (4 * (vi + vj)))
    assert float(scimeca_eq8(mi, vi, mj, vj)) == pytest.approx(printed, rel=1e-12, abs=1e-300)
    # per dimension, on arrays
    got = scimeca_eq8([mi, 0.0], [vi, 1.0], [mj, 0.0], [vj, 1.0])
    assert got.shape == (2,) and got[1] == pytest.approx(1.0) and got[0] == pytest.approx(printed)


def test_scimeca_eq8_falls_with_the_distance_of_the_means_not_their_sum():
    near = float(scimeca_eq8(2.0, 1.0, 2.1, 2.0))
    far = float(scimeca_eq8(2.0, 1.0, -2.0, 2.0))
    assert near > far > 0
    assert near == pytest.approx(math.sqrt(4 / 3) * math.exp(-0.01 / 12))


def test_benefit_per_second_per_pair_priors_are_normalised_per_row():
    b_hat = np.array([0.9, 0.6])
    prior = np.array([[2.0, 2.0], [1.0, 3.0]])  # rows not normalised, and differently
    dur = np.array([2.0, 0.5])
    got = benefit_per_second(b_hat, prior, dur)
    want = [(0.9 - (0.5**2 + 0.5**2)) / 2.0, (0.6 - (0.25**2 + 0.75**2)) / 0.5]
    np.testing.assert_allclose(got, want, rtol=1e-12)
    # integer inputs give the same numbers
    np.testing.assert_allclose(benefit_per_second([1, 1], [[1, 1], [1, 3]], [2, 1]), [0.25, 0.375])


@pytest.mark.parametrize("bad", [0.0, -1.0, np.inf, np.nan])
def test_benefit_per_second_refuses_durations_that_are_not_positive_and_finite(bad):
    with pytest.raises(InputError, match=r"^durations_s: movement durations must be finite"):
        benefit_per_second([0.9, 0.9], [0.5, 0.5], [1.0, bad])


def test_biased_benefit_stays_in_the_unit_interval_for_any_b_hat():
    got = biased_benefit([-0.5, 0.2, 1.5], [2, 2, 2])
    np.testing.assert_allclose(got, [0.0, 1 - 0.8**0.5, 1.0])


def test_rank_input_errors_name_their_field():
    b = _three_pair_beliefs()  # 3 pairs, 3 classes
    with pytest.raises(InputError, match=r"^prior: prior names unknown classes \['z'\]"):
        rank(b, prior={"a": 0.5, "z": 0.5})
    with pytest.raises(InputError, match=r"^n_sampled: expected \(3,\) values aligned"):
        rank(b, n_sampled=[1, 2])
    with pytest.raises(InputError, match=r"^durations_s: no value for pair"):
        rank(b, durations_s={"far@none": 1.0})
    with pytest.raises(InputError, match=r"^rng: the random policy needs"):
        choose_pair("random", rank(b))


def test_rank_per_pair_priors_must_have_one_row_per_pair():
    b = _three_pair_beliefs()
    rows = np.full((3, 3), 1 / 3)
    assert [x.pair for x in rank(b, prior=rows)] == [x.pair for x in rank(b)]
    for shape in ((2, 3), (4, 3)):
        with pytest.raises(InputError, match=r"^prior: expected a \(3, 3\) prior aligned"):
            rank(b, prior=np.full(shape, 1 / 3))


@pytest.mark.parametrize(("lead", "K"), [((3,), 0), ((0,), 3), ((2, 0), 2)])
def test_confusion_of_no_classes_or_no_pairs_keeps_its_shape(lead, K):
    C = confusion_matrix(np.zeros((*lead, K, 2)), np.broadcast_to(np.eye(2), (*lead, K, 2, 2)))
    assert C.shape == (*lead, K, K)


def test_a_covariance_without_positive_variance_is_refused_naming_covs():
    with pytest.raises(InputError, match=r"^covs: covariance matrices must be symmetric positive"):
        confusion_matrix(np.zeros((2, 2)), np.stack([np.eye(2), np.diag([1.0, 0.0])]))


def test_benefit_of_a_ruled_out_class_far_from_the_others_is_zero_not_nan():
    # Far-apart classes underflow to Ψ_ks = 0; a prior that rules class 1 out then gives its
    # eq. 9 term 0 / 0, which counts as nothing (classes with P_k = 0 add nothing).
    assert float(unbiased_benefit(np.eye(2), [1.0, 0.0])) == 1.0
    assert float(unbiased_benefit(np.eye(3), [0.5, 0.5, 0.0])) == pytest.approx(0.5 / 0.5 * 0.5 * 2)


def test_bc_in_chunks_equals_the_textbook_loop(monkeypatch):
    rng = np.random.default_rng(11)
    n, d = 10, 3
    mi, mj = rng.normal(size=(n, d)), rng.normal(size=(n, d))
    Si, Sj = random_spd(rng, d, (n,)), random_spd(rng, d, (n,))
    ref = [bc_loop(mi[k], Si[k], mj[k], Sj[k]) for k in range(n)]
    monkeypatch.setattr(ex, "_CHUNK", 3)  # 4 passes, the last one short
    np.testing.assert_allclose(bhattacharyya_coefficient(mi, Si, mj, Sj), ref, rtol=1e-10)


def test_bc_at_the_ends_of_float_range_equals_the_textbook_value():
    rng = np.random.default_rng(12)
    mi, mj = rng.normal(size=2), rng.normal(size=2)
    Si, Sj = random_spd(rng, 2, ()), random_spd(rng, 2, ())
    ref = bc_loop(mi, Si, mj, Sj)
    for unit in (1e-120, 1e120):  # metres as picometres or as light years, squared: ~1e±240
        got = bhattacharyya_coefficient(mi * unit, Si * unit**2, mj * unit, Sj * unit**2)
        assert float(got) == pytest.approx(ref, rel=1e-9)
    # 40 dimensions of very different widths: the determinants leave float range
    d, s1, s2 = 40, 1e-8, 2.0
    per_dim = math.log(math.sqrt(2 * math.sqrt(s1 * s2) / (s1 + s2)))
    got = bhattacharyya_coefficient(np.zeros(d), s1 * np.eye(d), np.zeros(d), s2 * np.eye(d))
    assert math.log(float(got)) == pytest.approx(d * per_dim, rel=1e-9)


def test_bc_and_information_gain_errors_name_their_field():
    with pytest.raises(InputError, match=r"^cov: covariance matrices must be symmetric positive"):
        bhattacharyya_coefficient([0.0, 0.0], np.diag([0.0, 1.0]), [1.0, 0.0], np.diag([0.0, 1.0]))
    b = _three_pair_beliefs()
    rng = np.random.default_rng(0)
    with pytest.raises(InputError, match=r"^n_samples: expected an integer >= 1"):
        expected_information_gain(b, rng=rng, n_samples=0)
    with pytest.raises(InputError, match=r"^pairs: unknown pair"):
        expected_information_gain(b, ["nope@none"], rng=rng)
    with pytest.raises(InputError, match=r"^prior: expected a \(2, 3\) prior, one row per pair"):
        expected_information_gain(b, ["far@none", "mid@none"], np.full((3, 3), 1 / 3), rng)


def test_shape_and_prior_errors_say_what_was_expected():
    with pytest.raises(
        InputError, match=r"^cov: expected \(\.\.\., d, d\) covariances, got shape \(2, 3\)$"
    ):
        bhattacharyya_coefficient([0.0, 0.0], np.ones((2, 3)), [0.0, 0.0], np.eye(2))
    with pytest.raises(InputError, match=r"^prior: prior probabilities must be finite and >= 0$"):
        unbiased_benefit(np.eye(2), [-1.0, 2.0])


def test_confusion_of_pairs_of_every_kind_at_once_equals_the_loop():
    # one pair with diagonal covariances, one whose classes share one, one full: three paths
    rng = np.random.default_rng(13)
    K, d = 4, 3
    m = rng.normal(size=(3, K, d))
    S = random_spd(rng, d, (3, K))
    S[0] = S[0] * np.eye(d)
    S[1] = S[1, :1]
    ref = [
        [[bc_loop(m[p, i], S[p, i], m[p, j], S[p, j]) for j in range(K)] for i in range(K)]
        for p in range(3)
    ]
    np.testing.assert_allclose(confusion_matrix(m, S), ref, rtol=1e-9, atol=1e-14)
    np.testing.assert_allclose(confusion_matrix(m[::-1], S[::-1]), ref[::-1], rtol=1e-9, atol=1e-14)
