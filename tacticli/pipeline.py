"""Moved to :mod:`tacticli.recipes.steps`; this name stays importable."""

from tacticli.recipes.steps import (
    Beliefs,
    Classification,
    Evaluations,
    Ranking,
    Replays,
    Table,
    Trials,
    step_names,
)

__all__ = [
    "Beliefs",
    "Classification",
    "Evaluations",
    "Ranking",
    "Replays",
    "Table",
    "Trials",
    "step_names",
]
