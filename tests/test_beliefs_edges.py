"""Edges of tacticli.beliefs that a mutation sample found unpinned (issue 19 part 6;
``MUTATION_SAMPLE=60 bash tests/mutation.sh tacticli/beliefs/``)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.special import softmax

from tacticli.beliefs import PairBeliefs
from tacticli.beliefs.calibration import format_rate
from tacticli.beliefs.selection import fold_ids
from tacticli.errors import InputError
from tacticli.features import FeatureTable


def _beliefs() -> tuple[PairBeliefs, np.ndarray]:
    rng = np.random.default_rng(7)
    X = np.vstack([rng.normal(size=(10, 2)), rng.normal(size=(10, 2)) + 1.0])
    y = ["a"] * 10 + ["b"] * 10
    return PairBeliefs().fit(X, y, "m@none"), X


def test_predict_proba_applies_the_prior_it_is_given():
    b, X = _beliefs()
    log_prior = np.log([0.9, 0.1])
    # Bayes by hand: the uniform-prior posterior reweighted by the prior, renormalised
    want = softmax(np.log(b.predict_proba(X[:5], "m@none")) + log_prior, axis=1)
    got = b.predict_proba(X[:5], "m@none", log_prior=log_prior)
    np.testing.assert_allclose(got, want, rtol=1e-10)


def test_removing_trials_of_an_unknown_pair_names_it():
    b, X = _beliefs()
    with pytest.raises(
        InputError, match=r"^pair: cannot remove trials of unknown pair\(s\) \[.*'x@none'.*\]"
    ):
        b.remove(X[:1], ["a"], "x@none")


@pytest.mark.parametrize("covariance", ["auto", "full", "diag", "pooled", "shrunk"])
def test_features_zero_in_most_trials_fit_and_give_finite_posteriors(covariance):
    # 25 of 27 features are 0 except in two trials (electrode deltas of a BioTac that barely
    # touched): cross-validation's downdates left 9e-18 of them, which set the feature's units
    # and made a covariance not positive definite (a LinAlgError traceback in replay identify)
    rng = np.random.default_rng(0)
    y = np.repeat(["box", "cup", "mug"], 5)
    X = np.zeros((15, 27))
    X[:, 0] = rng.normal(0.0, 1.0, 15) + np.repeat([0.0, 3.0, 6.0], 5)
    X[:, 1] = rng.normal(60.0, 3.0, 15)
    X[[4, 9], 2:] = rng.uniform(2.0, 11.0, (2, 25))
    b = PairBeliefs(covariance=covariance).fit(X, y, ["p@none"] * 15)
    p = b.predict_proba(X, "p@none")
    assert np.isfinite(p).all()
    np.testing.assert_allclose(p.sum(axis=1), 1.0, rtol=1e-12)


def test_a_nan_in_a_used_column_of_a_fitted_pair_is_refused_on_every_path():
    b, X = _beliefs()
    before = b.predict_proba(X, "m@none")
    bad = X[:2].copy()
    bad[1, 0] = np.nan
    for call, row in (
        (lambda: b.partial_fit(bad, ["a", "b"], "m@none"), 1),  # one pair: the replay's fast path
        (lambda: b.partial_fit(bad, ["a", "b"], ["m@none", "m@none"]), 1),
        (lambda: b.update(bad[1], "b", "m@none"), 0),
    ):
        with pytest.raises(
            InputError, match=rf"^X: pair 'm@none': row {row} has NaN in a used column \(columns"
        ):
            call()
    # nothing was added: the statistics and the posteriors are as before
    assert b.counts("m@none").tolist() == [10, 10]
    np.testing.assert_array_equal(b.predict_proba(X, "m@none"), before)


def test_decay_takes_factors_in_0_1_only():
    b, X = _beliefs()
    for factor in (0.0, -0.5, 1.5, 2.0):
        with pytest.raises(
            InputError, match=rf"^factor: expected a factor in \(0, 1\], got {factor}"
        ):
            b.decay(factor)
    before = b.predict_proba(X, "m@none")
    b.decay(1.0)  # the upper end: nothing forgotten
    np.testing.assert_array_equal(b.weights_, [[10.0, 10.0]])
    np.testing.assert_allclose(b.predict_proba(X, "m@none"), before, rtol=1e-12)


def test_a_singular_covariance_and_overflowing_moments_name_their_field():
    rng = np.random.default_rng(1)
    X = np.c_[rng.normal(size=20), np.full(20, 3.0)]  # a constant feature
    y = ["a"] * 10 + ["b"] * 10
    with pytest.raises(
        InputError,
        match=r"^reg: pair 'c@none': a class covariance is not positive definite \(a constant "
        r"feature with reg=0, or a damaged file\); fit with reg > 0$",
    ):
        PairBeliefs(reg=0.0, calibration="none").fit(X, y, "c@none")
    big = rng.normal(size=(20, 2)) * 1e200
    with pytest.raises(
        InputError,
        match=r"^X: pair 'o@none': its features are too large: their moments overflow float64; "
        r"rescale them$",
    ):
        PairBeliefs(calibration="none").fit(big, y, "o@none")


def test_rows_of_the_wrong_width_name_the_table_and_the_pair_widths():
    rng = np.random.default_rng(2)
    X = np.full((20, 3), np.nan)
    X[:10, :2] = rng.normal(size=(10, 2))  # pair p uses columns 0 and 1 of a 3-column table
    X[10:, :3] = rng.normal(size=(10, 3))
    b = PairBeliefs().fit(X, ["a", "b"] * 10, ["p@none"] * 10 + ["q@none"] * 10)
    with pytest.raises(
        InputError, match=r"^X: pair 'p@none': expected 3 \(table\) or 2 \(pair\) columns, got 5$"
    ):
        b.log_likelihood(np.zeros((4, 5)), ["p@none", "q@none", "p@none", "q@none"])


def test_the_student_prior_needs_more_than_d_plus_1_degrees_of_freedom():
    _, X = _beliefs()
    y = ["a"] * 10 + ["b"] * 10
    with pytest.raises(InputError, match=r"^prior_dof: expected prior_dof > d \+ 1 = 3, got 3\.0$"):
        PairBeliefs(density="student", prior_dof=3.0).fit(X, y, "m@none")
    ok = PairBeliefs(density="student", prior_dof=3.5, calibration="none").fit(X, y, "m@none")
    assert np.isfinite(ok.log_likelihood(X, "m@none")).all()


def test_fold_ids_without_features_rank_trials_by_position():
    rng = np.random.default_rng(3)
    r, k = rng.integers(0, 3, 200), rng.integers(0, 4, 200)
    seen: dict[tuple[int, int], int] = {}
    want = []
    for key in zip(r.tolist(), k.tolist(), strict=True):  # a trial's rank among its (r, k)
        want.append(seen.get(key, 0) % 5)
        seen[key] = seen.get(key, 0) + 1
    assert fold_ids(r, k, 5).tolist() == want
    assert fold_ids(np.zeros(0, int), np.zeros(0, int), 5).tolist() == []  # no trials, no folds


def test_a_summary_without_its_threshold_reads_as_the_default_one():
    assert format_rate({"claims": 0}) == "no claim >= 0.98"
    assert format_rate({"claims": 0, "threshold": 0.9}) == "no claim >= 0.9"


def test_bad_weights_and_widths_say_what_was_expected():
    b, X = _beliefs()
    y = ["a"] * 10 + ["b"] * 10
    for w, message in (
        (np.ones(3), r"^sample_weight: expected shape \(20,\), got \(3,\)$"),
        (np.r_[-1.0, np.ones(19)], r"^sample_weight: weights must be finite and >= 0$"),
        (np.r_[np.nan, np.ones(19)], r"^sample_weight: weights must be finite and >= 0$"),
    ):
        with pytest.raises(InputError, match=message):
            PairBeliefs().fit(X, y, "m@none", sample_weight=w)
    with pytest.raises(InputError, match=r"^X: expected 2 columns as in fit, got 3$"):
        b.partial_fit(np.zeros((1, 3)), ["a"], "m@none")


def test_removing_every_trial_of_heavily_weighted_classes_leaves_them_empty():
    # sums of weights of very different sizes do not cancel exactly: removing the trials one at
    # a time leaves -2.5e-12 where 0 was meant; the other class's 6e6 sets the tolerance
    rng = np.random.default_rng(4)
    w_a = np.array([63.69616873214543, 269.7867137638703, 40973.52393619469])
    w_a = np.r_[w_a, 165.27635528529095, 813.2702392002724, 91.27555772777217]
    w = np.r_[w_a, np.full(6, 1e6)]
    X, y = rng.normal(size=(12, 2)), ["a"] * 6 + ["b"] * 6
    b = PairBeliefs(calibration="none").fit(X, y, "p@none", sample_weight=w)
    for i in range(5, -1, -1):
        b.remove(X[i : i + 1], y[i : i + 1], "p@none", sample_weight=w[i : i + 1])
    assert b.counts("p@none").tolist() == [0, 6]
    assert b.weights_.tolist() == [[0.0, 6e6]]  # exactly empty
    with pytest.raises(InputError, match=r"^y: pair 'p@none': cannot remove trials of a class"):
        b.remove(X[:1], y[:1], "p@none")


def test_removing_more_than_was_added_is_refused():
    X = np.random.default_rng(5).normal(size=(4, 2))
    y = ["a", "a", "b", "b"]
    b = PairBeliefs(calibration="none").fit(X, y, "p@none")
    for rows, w in (([0, 1, 0], None), ([0], [5.0])):  # three trials of two; weight 5 of 1
        with pytest.raises(
            InputError, match=r"^X: pair 'p@none': removed more trials than were added$"
        ):
            PairBeliefs(calibration="none").fit(X, y, "p@none").remove(
                X[rows], [y[i] for i in rows], "p@none", sample_weight=w
            )
    assert b.counts("p@none").tolist() == [2, 2]


def test_temperatures_maximise_the_log_probability_within_their_bounds():
    from scipy.optimize import minimize_scalar
    from scipy.special import log_softmax

    from tacticli.beliefs.selection import BETA_MIN, fit_temperature

    rng = np.random.default_rng(6)
    # row 0: always sure of the wrong class (best at the bound); 1: overconfident, sometimes
    # wrong (inside); 2: always right (beta = 1)
    L0 = np.tile([0.0, 8.0, 2.0], (6, 1))
    L1 = rng.normal(0, 30, (40, 3))
    L2 = np.tile([9.0, 0.0, 1.0], (5, 1))
    L = np.vstack([L0, L1, L2])
    k = np.r_[
        np.zeros(6, int), np.argmax(L1 + rng.normal(0, 25, (40, 3)), axis=1), np.zeros(5, int)
    ]
    r = np.repeat([0, 1, 2], [6, 40, 5])
    w = rng.uniform(0.5, 1.5, len(r))
    beta, score = fit_temperature(L, r, k, w, 3, True)

    def objective(b, m):
        return float(np.sum(w[m] * log_softmax(b * L[m], axis=1)[np.arange(m.sum()), k[m]]))

    assert beta[0] == BETA_MIN and beta[2] == 1.0
    m1 = r == 1
    best = minimize_scalar(lambda b: -objective(b, m1), bounds=(BETA_MIN, 1.0), method="bounded",
                           options={"xatol": 1e-12})  # fmt: skip
    assert BETA_MIN < beta[1] < 1.0 and beta[1] == pytest.approx(best.x, rel=1e-6)
    for j in range(3):
        m = r == j
        assert score[j] == pytest.approx(objective(beta[j], m) / w[m].sum(), rel=1e-12)


def _labelled_table(source: str = "") -> FeatureTable:
    """Pair a@none uses 2 columns, b@none 1 (NaN in the other); objects h0, h1 hard, s0, s1 soft,
    5 trials of each per pair; the last trial of s1 per pair has no label."""
    rng = np.random.default_rng(8)
    rows = []
    for o, c, shift in (
        ("h0", "hard", 0.0),
        ("h1", "hard", 0.3),
        ("s0", "soft", 2.0),
        ("s1", "soft", 2.4),
    ):
        for pair, d in (("a", 2), ("b", 1)):
            for i in range(5):
                x = np.full(2, np.nan)
                x[:d] = rng.normal(shift, 1.0, d)
                rows.append((o, "" if (o == "s1" and i == 4) else c, pair, x))
    return FeatureTable(
        trial_id=[f"t{i}" for i in range(len(rows))],
        object=[r[0] for r in rows],
        movement=[r[2] for r in rows],
        morphology=["none"] * len(rows),
        X=np.array([r[3] for r in rows]),
        labels={"stiffness": [r[1] for r in rows]},
        source=source,
    )


def test_classify_table_gives_the_gaussian_posteriors_of_every_trial_and_object():
    from scipy.special import softmax
    from scipy.stats import multivariate_normal

    from tacticli.beliefs import classify_table, fit_table

    tab = _labelled_table()
    b = fit_table(tab, "stiffness", covariance="full", reg=0.0)  # a temperature per pair
    y, pair = tab.y_for("stiffness"), tab.pair
    ll = np.zeros((len(y), 2))  # by hand: the sample mean and covariance of the labelled rows
    for p, cols in (("a@none", [0, 1]), ("b@none", [0])):
        m = pair == p
        for k, c in enumerate(("hard", "soft")):
            Z = tab.X[m & (y == c)][:, cols]
            cov = np.atleast_2d(np.cov(Z.T))
            ll[m, k] = multivariate_normal(Z.mean(0), cov).logpdf(tab.X[m][:, cols])
        assert b.temperature_[p] > 1.05  # posteriors are of the log-likelihoods / T
        ll[m] /= b.temperature_[p]
    out = classify_table(b, tab, "stiffness")
    assert out["classes"] == ["hard", "soft"]
    post = np.array([r["posterior"] for r in out["rows"]])
    np.testing.assert_allclose(post, softmax(ll, axis=1), rtol=1e-9)
    want_pred = np.array(["hard", "soft"])[ll.argmax(1)]
    assert [r["predicted"] for r in out["rows"]] == want_pred.tolist()
    assert [r["p"] for r in out["rows"]] == pytest.approx(post.max(1).tolist(), rel=1e-12)
    assert [r["true"] for r in out["rows"]] == [v or None for v in y.tolist()]
    assert [r["id"] for r in out["rows"]] == tab.trial_id.tolist()
    assert [r["pairs"] for r in out["rows"]] == [[p] for p in pair.tolist()]
    scored = y != ""
    assert out["accuracy"] == pytest.approx(np.mean(want_pred[scored] == y[scored]))
    cal = out["calibration"]
    truth = (y[scored] == "soft").astype(int)
    brier = np.mean(np.sum((post[scored] - np.eye(2)[truth]) ** 2, axis=1))
    assert cal["n"] == scored.sum() == 38 and cal["brier"] == pytest.approx(brier, rel=1e-9)
    # per object: the log-likelihoods of all its trials add up; an object of one label is true
    obj = classify_table(b, tab, "stiffness", per_object=True)
    assert [r["id"] for r in obj["rows"]] == ["h0", "h1", "s0", "s1"]
    for r in obj["rows"]:
        m = tab.object == r["id"]
        np.testing.assert_allclose(r["posterior"], softmax(ll[m].sum(0)), rtol=1e-9)
        assert r["true"] == ("hard" if r["id"].startswith("h") else "soft")
        assert r["pairs"] == ["a@none", "b@none"]
    # no task: nothing to score
    bare = classify_table(b, tab)
    assert bare["accuracy"] is None and bare["calibration"] is None
    assert all(r["true"] is None for r in bare["rows"])
    # a table one column narrower is padded with NaN: pair b only uses column 0
    narrow = tab.subset(pair == "b@none")
    narrow = dataclasses.replace(narrow, X=narrow.X[:, :1])
    got = classify_table(b, narrow, "stiffness")["rows"]
    np.testing.assert_allclose([r["posterior"] for r in got], post[pair == "b@none"], rtol=1e-12)


def test_classify_and_fit_table_refuse_what_they_cannot_score():
    from tacticli.beliefs import classify_table, fit_table

    tab = _labelled_table(source="t.features.csv")
    b = fit_table(tab, "stiffness", covariance="full", calibration="none")
    other = dataclasses.replace(tab, movement=np.where(tab.movement == "a", "z", tab.movement))
    with pytest.raises(
        InputError,
        match=r"^t\.features\.csv: pair: the beliefs know no pair\(s\) \['z@none'\] \(they have "
        r"\['a@none', 'b@none'\]\)$",
    ):
        classify_table(b, other)
    far = tab.X.copy()
    far[3, 0] = 1e200  # t3: every density underflows
    with pytest.raises(
        InputError,
        match=r"^t\.features\.csv: X: trial t3: its features are too far from every class of pair "
        r"'a@none' for a posterior \(every density underflows; 1 such trial\(s\)\)$",
    ):
        classify_table(b, dataclasses.replace(tab, X=far))
    one = dataclasses.replace(
        tab, labels={"stiffness": np.where(tab.y_for("stiffness") == "", "", "hard")}
    )
    with pytest.raises(
        InputError,
        match=r"^t\.features\.csv: stiffness: task 'stiffness' needs at least 2 classes, found "
        r"\['hard'\]$",
    ):
        fit_table(one, "stiffness")
    none = dataclasses.replace(tab, labels={"stiffness": np.full(len(tab.X), "")})
    with pytest.raises(
        InputError,
        match=r"^t\.features\.csv: stiffness: no trial has a label for task 'stiffness'$",
    ):
        fit_table(none, "stiffness")
    nan = tab.X.copy()
    nan[0, 1] = np.nan  # pair a's column 1 in one of its rows
    with pytest.raises(InputError, match=r"^t\.features\.csv: X: pair 'a@none': row 0 has NaN"):
        fit_table(dataclasses.replace(tab, X=nan), "stiffness")


def test_fit_table_weights_sessions_by_their_half_life():
    from tacticli.beliefs import fit_table

    tab = _labelled_table()
    sessions = np.where(np.arange(len(tab.X)) % 2 == 0, "1", "2")
    tab = dataclasses.replace(tab, session=sessions)
    b = fit_table(tab, "stiffness", half_life=1.0, covariance="full", calibration="none")
    y = tab.y_for("stiffness")
    for p, row in (("a@none", 0), ("b@none", 1)):
        m = (tab.pair == p) & (y != "")
        want = [np.sum(np.where(sessions[m & (y == c)] == "2", 1.0, 0.5)) for c in ("hard", "soft")]
        np.testing.assert_allclose(b.weights_[row], want)


def test_bad_parameters_name_their_field_and_what_was_expected():
    _, X = _beliefs()
    y = ["a"] * 10 + ["b"] * 10
    cases = [
        (
            {"covariance": "spherical"},
            r"^covariance: expected one of \('auto', 'full', 'diag', 'pooled', 'shrunk'\), got "
            r"'spherical'$",
        ),
        (
            {"density": "cauchy"},
            r"^density: expected one of \('gaussian', 'student'\), got 'cauchy'$",
        ),
        (
            {"density": "student", "covariance": "pooled"},
            r"^covariance: density='student' works with covariance 'full' or 'diag' \(its NIW "
            r"prior already shrinks towards the pooled covariance\), got 'pooled'$",
        ),
        ({"shrinkage": 1.5}, r"^shrinkage: expected None or a float in \[0, 1\], got 1\.5$"),
        ({"shrinkage": -0.1}, r"^shrinkage: expected None or a float in \[0, 1\], got -0\.1$"),
        ({"reg": -1e-3}, r"^reg: expected a finite value >= 0, got -0\.001$"),
        ({"reg": np.inf}, r"^reg: expected a finite value >= 0, got inf$"),
        ({"prior_kappa": 0.0}, r"^prior_kappa: expected > 0, got 0\.0$"),
        (
            {"calibration": "platt"},
            r"^calibration: expected one of \('temperature', 'none'\), got 'platt'$",
        ),
        ({"cv_folds": 1}, r"^cv_folds: expected an integer >= 2, got 1$"),
        ({"cv_folds": 2.0}, r"^cv_folds: expected an integer >= 2, got 2\.0$"),
    ]
    for params, message in cases:
        with pytest.raises(InputError, match=message):
            PairBeliefs(**params).fit(X, y, "m@none")
    for params in ({"shrinkage": 0.0}, {"shrinkage": 1.0}, {"reg": 0.0}, {"cv_folds": np.int64(2)}):
        assert PairBeliefs(**params).fit(X, y, "m@none").classes_.tolist() == ["a", "b"]


def test_features_of_object_dtype_are_read_as_floats():
    # e.g. a pandas frame's .values: an update takes them as the floats they hold
    b, X = _beliefs()
    ref, _ = _beliefs()
    b.partial_fit(np.array(X[:3], dtype=object), ["a", "b", "a"], "m@none")
    ref.partial_fit(X[:3], ["a", "b", "a"], "m@none")
    np.testing.assert_array_equal(b.log_likelihood(X, "m@none"), ref.log_likelihood(X, "m@none"))
    np.testing.assert_array_equal(
        b.log_likelihood(np.array(X, dtype=object), "m@none"), ref.log_likelihood(X, "m@none")
    )


@pytest.mark.parametrize("covariance", ["full", "auto"])
@pytest.mark.parametrize("calibration", ["none", "temperature"])
def test_a_singular_pair_is_named_on_every_path(covariance, calibration):
    # the temperature's cross-validation meets the singular covariance first; a fine pair of the
    # same width estimated beside it does not hide which pair it is
    rng = np.random.default_rng(2)
    good = rng.normal(size=(20, 2))
    bad = np.c_[rng.normal(size=20), np.full(20, 3.0)]
    X, y = np.vstack([good, bad]), ["a", "b"] * 20
    pairs = ["a@none"] * 20 + ["c@none"] * 20
    with pytest.raises(InputError, match=r"^reg: pair 'c@none': a class covariance is not posi"):
        PairBeliefs(covariance=covariance, reg=0.0, calibration=calibration).fit(X, y, pairs)


def test_every_covariance_is_exactly_symmetric_the_broad_prior_included():
    rng = np.random.default_rng(23)  # a case where the total covariance's sums differ by 1 ulp
    X = rng.normal(size=(27, 4)) @ rng.normal(size=(4, 4)) * 10.0 ** rng.integers(-3, 4, 4) + 3.0
    y = np.repeat(["a", "b", "c"], 9)
    for covariance in ("full", "diag", "pooled", "shrunk"):
        b = PairBeliefs(covariance=covariance, classes=["a", "b", "c", "empty"])
        C = b.fit(X, y, "p@none").covariance_of("p@none")
        assert np.array_equal(C, np.swapaxes(C, -1, -2)), covariance


def test_a_claim_count_without_a_rate_reads_as_no_claim():
    assert format_rate({"claims": 3, "wrong_claim_rate": None}) == "no claim >= 0.98"
    assert format_rate({"claims": 3, "wrong_claim_rate": float("nan"), "threshold": 0.9}) == (
        "no claim >= 0.9"
    )


@pytest.mark.parametrize("density", ["gaussian", "student"])
def test_rows_of_pairs_in_very_uneven_numbers_match_scipy(density):
    from scipy import stats

    rng = np.random.default_rng(9)
    pairs = np.repeat(["p@none", "q@none", "r@none"], [100, 6, 6])
    X = rng.normal(size=(112, 2)) + np.where(pairs == "q@none", 2.0, 0.0)[:, None]
    y = np.array(["a", "b"] * 56)
    b = PairBeliefs(covariance="full", density=density).fit(X, y, pairs)
    ll = b.log_likelihood(X, pairs)  # one width, 100 rows of one pair, 6 of the others
    dof = {g.pairs[i]: g.dof[i] for g in b.groups() for i in range(len(g.pairs))}
    for i in range(0, 112, 5):
        p = pairs[i]
        ref = []
        for k in range(2):
            mu, cov, nu = b.mean(p)[k], b.covariance_of(p)[k], dof[p][k]
            if np.isfinite(nu):  # Student-t: covariance = shape nu / (nu - 2)
                ref.append(stats.multivariate_t(mu, cov * (nu - 2) / nu, df=nu).logpdf(X[i]))
            else:
                ref.append(stats.multivariate_normal(mu, cov).logpdf(X[i]))
        np.testing.assert_allclose(ll[i], ref, rtol=1e-10)


def test_the_student_prior_defaults_to_a_tenth_of_a_trial_and_d_plus_2_dof():
    # NIW posterior by hand (Murphy 2007): mu_n = (k0 mu0 + n xbar) / (k0 + n), mu0 the pair's
    # grand mean; predictive dof = nu0 + n - d + 1 with nu0 = d + 2
    rng = np.random.default_rng(10)
    X = np.vstack([rng.normal(size=(4, 2)), rng.normal(size=(7, 2)) + 3.0])
    y = ["a"] * 4 + ["b"] * 7
    b = PairBeliefs(density="student", calibration="none").fit(X, y, "p@none")
    mu0 = X.mean(0)
    for k, (rows, n) in enumerate(((slice(0, 4), 4), (slice(4, 11), 7))):
        want = (0.1 * mu0 + n * X[rows].mean(0)) / (0.1 + n)
        np.testing.assert_allclose(b.mean("p@none")[k], want, rtol=1e-12)
    (g,) = b.groups()
    np.testing.assert_array_equal(g.dof[0], [4 + 4 - 2 + 1, 4 + 7 - 2 + 1])


def test_auto_with_the_student_density_chooses_among_student_candidates_only():
    rng = np.random.default_rng(11)
    X = np.vstack([rng.normal(size=(12, 2)), rng.normal(size=(12, 2)) + 2.0])
    b = PairBeliefs(covariance="auto", density="student").fit(X, ["a"] * 12 + ["b"] * 12, "p@none")
    assert set(b.cv_scores_["p@none"]) == {"student", "student-diag"}
    assert b.choice_["p@none"] in ("student", "student-diag")


def test_sessions_missing_from_the_order_are_named():
    from tacticli.beliefs import session_weights

    with pytest.raises(InputError, match=r"^order: sessions \['c'\] are not in order$"):
        session_weights(["a", "b", "c"], 1.0, order=["a", "b"])


def test_unit_weight_sums_take_every_moment_from_its_place(monkeypatch):
    # the columns of [1, u, u∘u] (outer) [1, u, u∘u] each moment sits in, worked out afresh
    from tacticli.beliefs import statistics

    monkeypatch.setattr(statistics, "_UNIT_COLUMNS", {})
    rng = np.random.default_rng(12)
    for d in (1, 2, 3, 5):
        u = rng.normal(size=d)
        b = np.r_[1.0, u, u * u]
        got = np.outer(b, b).ravel()[statistics._unit_columns(d)]
        uu = u * u
        want = np.r_[1.0, 1.0, u, np.outer(u, u).ravel(), np.outer(uu, u).ravel()]
        np.testing.assert_array_equal(got, np.r_[want, np.outer(uu, uu).ravel()])


def test_a_trial_given_in_its_pairs_own_columns_updates_as_a_table_row():
    rng = np.random.default_rng(13)
    X = np.full((20, 3), np.nan)
    X[:, 1:] = rng.normal(size=(20, 2))  # the pair uses columns 1 and 2 of a 3-column table
    y = ["a", "b"] * 10
    a = PairBeliefs(calibration="none").fit(X, y, "p@none")
    b = PairBeliefs(calibration="none").fit(X, y, "p@none")
    x = rng.normal(size=2)
    a.update(x, "a", "p@none")  # (d_p,) features
    b.update(np.r_[np.nan, x], "a", "p@none")  # the (D,) table row
    np.testing.assert_array_equal(a.log_likelihood(X, "p@none"), b.log_likelihood(X, "p@none"))
    assert a.counts("p@none").tolist() == [11, 10]


def test_weights_that_sum_below_1_give_the_unit_weights_beliefs():
    # reliability weights: scaling them all leaves means and covariances as they were, the broad
    # prior of an empty class (the pair's grand mean and total covariance) included
    rng = np.random.default_rng(14)
    X = np.vstack([rng.normal(size=(6, 2)), rng.normal(size=(6, 2)) + 2.0])
    y = ["a"] * 6 + ["b"] * 6
    unit = PairBeliefs(classes=["a", "b", "c"], calibration="none").fit(X, y, "p@none")
    tiny = PairBeliefs(classes=["a", "b", "c"], calibration="none")
    tiny.fit(X, y, "p@none", sample_weight=np.full(12, 0.05))
    np.testing.assert_allclose(tiny.mean("p@none"), unit.mean("p@none"), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(tiny.mean("p@none")[2], X.mean(0), rtol=1e-12)
    np.testing.assert_allclose(
        tiny.covariance_of("p@none"), unit.covariance_of("p@none"), rtol=1e-10
    )


def test_calibration_summaries_count_wrong_claims_and_take_0_1_for_correct():
    from tacticli.beliefs.calibration import calibration_summary

    conf = [0.99, 0.995, 0.5, 0.999, 0.7]
    s = calibration_summary(conf, [True, False, True, False, True])
    assert (s["claims"], s["wrong_claims"]) == (3, 2)  # by hand: 3 at >= 0.98, 2 of them wrong
    assert calibration_summary(conf, [1, 0, 1, 0, 1]) == s


def test_a_half_life_must_be_positive():
    from tacticli.beliefs import session_weights

    with pytest.raises(InputError, match=r"^half_life: expected half_life > 0, got 0$"):
        session_weights(["a"], 0)


def test_auto_pairs_of_one_width_each_use_their_own_choice():
    # each pair's densities are those of its chosen model fitted on it alone (the single models
    # are checked against numpy and scikit-learn in test_beliefs.py)
    rng = np.random.default_rng(0)
    Xs, ys, ps = [], [], []
    A = np.array([[1.0, 0.95], [0.95, 1.0]])
    for c, m in (("a", 0.0), ("b", 1.5)):
        Xs.append(rng.multivariate_normal([m, 0.0], A, 40))
        Xs.append(rng.normal(size=(5, 2)) * [1.0, 3.0] + [2.0 * m, 0.0])
        ys += [c] * 45
        ps += ["p@none"] * 40 + ["q@none"] * 5
    X, y, pairs = np.vstack(Xs), np.array(ys), np.array(ps)
    b = PairBeliefs(covariance="auto").fit(X, y, pairs)
    assert len(set(b.choice_.values())) == 2  # the two pairs chose differently
    ll = b.log_likelihood(X, pairs)
    for p, choice in b.choice_.items():
        m = pairs == p
        alone = PairBeliefs(covariance=choice, calibration="none").fit(X[m], y[m], p)
        np.testing.assert_allclose(ll[m], alone.log_likelihood(X[m], p), rtol=1e-12)


def test_infinite_features_and_unknown_labels_name_x_and_y_on_every_path():
    # the CLI's one-line errors read "<field>: ..."; a lost field would print a bare message
    b, X = _beliefs()
    inf = X[:2].copy()
    inf[0, 0] = np.inf
    for call in (
        lambda: PairBeliefs().fit(inf, ["a", "b"], "m@none"),
        lambda: b.partial_fit(inf, ["a", "b"], "m@none"),  # the replay's fast path
        lambda: b.partial_fit(inf, ["a", "b"], ["m@none", "m@none"]),
    ):
        with pytest.raises(InputError, match=r"^X: features must be finite") as exc:
            call()
        assert exc.value.field == "X"
    for call in (
        lambda: b.partial_fit(X[:1], ["c"], "m@none"),
        lambda: b.partial_fit(X[:1], ["c"], ["m@none"]),
    ):
        with pytest.raises(InputError, match=r"^y: label 'c' is not among classes") as exc:
            call()
        assert exc.value.field == "y"


@pytest.mark.parametrize("classes", [list("abcd"), list("dbca")])
def test_updates_of_four_classes_on_the_fast_path_equal_one_fit_of_all_rows(classes):
    rng = np.random.default_rng(4)
    y = np.repeat(list("abcd"), 6)
    X = rng.normal(size=(24, 2)) + np.repeat(np.arange(4), 6)[:, None]
    first, later = np.arange(24) % 3 != 0, np.arange(24) % 3 == 0
    b = PairBeliefs(calibration="none", classes=classes).fit(X[first], y[first], "m@none")
    b.partial_fit(X[later], y[later].tolist(), "m@none")  # one pair id: the replay's fast path
    whole = PairBeliefs(calibration="none", classes=classes).fit(X, y, "m@none")
    assert b.counts("m@none").tolist() == whole.counts("m@none").tolist() == [6, 6, 6, 6]
    np.testing.assert_allclose(
        b.predict_proba(X, "m@none"), whole.predict_proba(X, "m@none"), rtol=1e-10, atol=1e-12
    )
