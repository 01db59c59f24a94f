"""The records of a live co-optimisation: its decision record's JSON schema
(:data:`COOPT_DECISION_SCHEMA`), its options and its result."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

COOPT_DECISION_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "tacticli.CooptDecision",
    "description": "One iteration of a live co-optimisation (0: the initial belief): the pair "
    "the policy chose and why, the mount it needed, each object's trial and the pair's "
    "held-out accuracy after the update.",
    "type": "object",
    "required": [
        "kind",
        "session",
        "iteration",
        "policy",
        "seed",
        "run",
        "pair",
        "trials",
        "outcome",
        "accuracy",
        "mounted",
        "changed",
    ],
    "properties": {
        "kind": {"const": "coopt"},
        "session": {"type": "string"},
        "iteration": {"type": "integer", "minimum": 0},
        "policy": {"enum": ["bayes", "systematic", "random", "infogain"]},
        "seed": {"type": "integer"},
        "run": {"type": "integer", "minimum": 0},
        "options": {"type": "object"},
        "task": {"type": "string"},
        "pairs": {"type": "array", "items": {"type": "string"}},
        "objects": {"type": "object", "additionalProperties": {"type": "string"}},
        "pair": {"type": ["string", "null"]},
        "ranking": {"type": "array"},
        "mounted": {"type": ["string", "null"]},
        "changed": {"type": "boolean"},
        "mounts": {"type": "integer", "minimum": 0},
        "trials": {
            "type": "array",
            "items": {
                "type": "object",
                "required": ["pair", "object", "outcome", "trial_id"],
                "properties": {
                    "pair": {"type": "string"},
                    "object": {"type": "string"},
                    "outcome": {"enum": ["done", "failed", "refused", "timeout"]},
                    "reason": {"type": "string"},
                    "trial_id": {"type": ["string", "null"]},
                    "reused": {"type": "boolean"},
                },
            },
        },
        "outcome": {"enum": ["done", "refused", "failed", "timeout"]},
        "accuracy": {"type": ["number", "null"]},
        "initial_accuracy": {"type": "object", "additionalProperties": {"type": "number"}},
        "best_so_far": {"type": ["number", "null"]},
        "best_pair": {"type": ["string", "null"]},
        "best_accuracy": {"type": ["number", "null"]},
        "n_sampled": {"type": "integer"},
        "iteration_s": {"type": ["number", "null"]},
        "accuracy_after": {"type": "object", "additionalProperties": {"type": "number"}},
        "message": {"type": "string"},
    },
}


ROW_KEYS = ("iteration", "pair", "accuracy", "best_so_far", "best_pair", "best_accuracy",
            "changed", "mounts")  # fmt: skip


@dataclass(frozen=True)
class CooptOptions:
    """How a live co-optimisation runs (``replay coopt``'s names and defaults)."""

    policy: str = "bayes"
    iterations: int = 40
    seed: int = 0
    run: int = 0
    sweep: str = "shuffled"
    n_info_samples: int = 64
    covariance: str = "full"
    density: str = "gaussian"
    per_second: bool = False
    change_s: float = 60.0
    timeout_s: float = 10.0
    retries: int = 2


@dataclass
class CooptResult:
    """What a live co-optimisation did: one row per iteration, the best pair, why it stopped."""

    path: str
    task: str
    rows: list[dict[str, Any]] = field(default_factory=list)
    initial_accuracy: dict[str, float] = field(default_factory=dict)
    final_accuracy: dict[str, float] = field(default_factory=dict)
    best_pair: str | None = None
    best_accuracy: float | None = None
    mounts: int = 0
    trials: int = 0
    robot_s: float = 0.0
    stopped: str = "done"
    reason: str = ""

    def summary(self) -> dict[str, Any]:
        return {
            "path": self.path,
            "task": self.task,
            "iterations": len(self.rows),
            "best_pair": self.best_pair,
            "best_accuracy": self.best_accuracy,
            "trials": self.trials,
            "mounts": self.mounts,
            "morphology_changes": max(self.mounts - 1, 0),
            "robot_s": self.robot_s,
            "stopped": self.stopped,
            "reason": self.reason,
        }
