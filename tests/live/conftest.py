"""Fixtures shared by the live tests."""

from __future__ import annotations

import pytest

from tacticli.beliefs import PairBeliefs, write_beliefs
from tacticli.encode import PairPCA
from tacticli.importers.scimeca import import_scimeca
from tacticli.store import read_trials

from .helpers import SESSION


@pytest.fixture(scope="session")
def exp1(datasets, tmp_path_factory):
    """Scimeca's experiment_1 imported once: (trials, PCA table, texture beliefs file); the
    recording is ``exp1.mcap`` beside the beliefs."""
    tmp = tmp_path_factory.mktemp("exp1")
    import_scimeca(datasets / "scimeca2020" / SESSION, tmp / "exp1.mcap")
    trials = read_trials(tmp / "exp1.mcap")
    table = PairPCA().fit_transform(trials)
    y = table.y_for("texture")
    b = PairBeliefs(classes=sorted(set(y.tolist()))).fit(table.X, y, table.pair)
    path = tmp / "texture.beliefs.npz"
    write_beliefs(path, b, task="texture", encoder=table.encoder)
    return trials, table, path
