from __future__ import annotations

import numpy as np
import pytest

from tacticli.encode import PairStandardizer, encoder_from_dict
from tacticli.errors import NotFittedError
from tacticli.features import FeatureTable


def _table() -> FeatureTable:
    rng = np.random.default_rng(0)
    X = np.full((30, 2), np.nan)
    X[:20] = rng.normal([5.0, -3.0], [2.0, 0.5], (20, 2))
    X[20:, 0] = rng.normal(100.0, 10.0, 10)  # a 1-D pair
    return FeatureTable(
        trial_id=[f"t{i}" for i in range(30)],
        object=["o"] * 30,
        movement=["slide"] * 20 + ["press"] * 10,
        morphology=["none"] * 30,
        X=X,
        feature_names={"slide@none": ["texture", "fineness"], "press@none": ["compliance"]},
    )


def test_per_pair_z_scores_with_training_statistics():
    tab = _table()
    train = tab.subset(np.r_[0:15, 20:27])
    enc = PairStandardizer().fit(train)
    z_train = enc.transform(train)
    for p in ("slide@none", "press@none"):
        Z = z_train.X_for(p)
        np.testing.assert_allclose(Z.mean(0), 0, atol=1e-12)
        np.testing.assert_allclose(Z.std(0), 1, atol=1e-12)
    # held-out rows use the training mean and standard deviation, not their own
    test = tab.subset(np.r_[15:20])
    Xtr = train.X_for("slide@none")
    np.testing.assert_allclose(
        enc.transform(test).X_for("slide@none"),
        (test.X_for("slide@none") - Xtr.mean(0)) / Xtr.std(0),
        rtol=1e-12,
    )
    assert z_train.names_for("slide@none") == ["texture", "fineness"]
    assert z_train.n_features("press@none") == 1
    again = encoder_from_dict(enc.to_dict())
    np.testing.assert_array_equal(again.transform(test).X, enc.transform(test).X)
    with pytest.raises(NotFittedError):
        PairStandardizer().to_dict()
