"""Shared CLI output helpers."""

from __future__ import annotations

import json

import numpy as np

from tacticli.cli import _common
from tacticli.cli._common import to_json


def test_json_is_indented_unless_large(monkeypatch):
    doc = {"pair": "a0@0mm", "confusion": np.eye(3), "b_hat": np.float64(0.5)}
    small = to_json(doc)
    assert "\n  " in small and json.loads(small)["confusion"] == np.eye(3).tolist()
    monkeypatch.setattr(_common, "PRETTY_JSON_LIMIT", 20)
    large = to_json(doc)
    assert "\n" not in large and json.loads(large) == json.loads(small)
