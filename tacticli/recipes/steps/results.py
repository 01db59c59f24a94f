"""What recipe steps return: in-memory results (trials, a features table, beliefs, a ranking, a
classification, evaluations, replays, an exploration) that later steps take by step id, each
with the summary the report shows."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from tacticli.features import FeatureTable
from tacticli.records import Trial


@dataclass(frozen=True)
class Trials:
    """Trials in memory (an acquire or import step), and the MCAP file if one was written."""

    trials: tuple[Trial, ...]
    path: str | None = None

    def summary(self) -> dict[str, Any]:
        objects = sorted({t.object for t in self.trials})
        pairs = sorted({t.pair for t in self.trials})
        sessions = sorted({t.session for t in self.trials})
        return {
            "trials": len(self.trials),
            "objects": len(objects),
            "pairs": len(pairs),
            "sessions": sessions,
            "file": self.path,
        }


@dataclass(frozen=True)
class Table:
    table: FeatureTable
    path: str | None = None

    def summary(self) -> dict[str, Any]:
        t = self.table
        return {"trials": len(t), "pairs": len(t.pairs), "tasks": t.tasks, "file": self.path}


@dataclass(frozen=True)
class Beliefs:
    beliefs: Any
    task: str
    durations_s: dict[str, float]
    path: str | None = None
    encoder: dict[str, Any] | None = None  # the training table's, for classifying new trials
    fingerprint: str | None = None  # the training table's encoding (tacticli.features)

    def summary(self) -> dict[str, Any]:
        b = self.beliefs
        return {
            "task": self.task,
            "pairs": len(b.pairs_),
            "classes": [str(c) for c in b.classes_],
            "file": self.path,
        }


@dataclass(frozen=True)
class Ranking:
    ranking: tuple[Any, ...]
    task: str

    def summary(self) -> dict[str, Any]:
        rows = [
            {
                "rank": i + 1,
                "pair": r.pair,
                "b_hat": round(float(r.b_hat), 4),
                "b_biased": round(float(r.b_biased), 4),
                "u": round(float(r.u), 4),
            }
            for i, r in enumerate(self.ranking)
        ]
        return {
            "task": self.task,
            "best_pair": rows[0]["pair"] if rows else None,
            "best_b_hat": rows[0]["b_hat"] if rows else None,
            "tables": {f"ranking ({self.task})": rows[:10]},
        }


@dataclass(frozen=True)
class Classification:
    """Posteriors of a classify step: :func:`tacticli.beliefs.classify_table`'s result."""

    result: dict[str, Any]
    task: str | None
    path: str | None = None

    def summary(self) -> dict[str, Any]:
        rows = [
            {"id": r["id"], "true": r["true"] or "", "predicted": r["predicted"], "p": r["p"]}
            for r in self.result["rows"]
        ]
        tables = {f"classify ({self.task or 'classes'})": rows[:20]}
        cal = self.result.get("calibration")
        if cal:
            tables["calibration (reliability, held-out confidence bins)"] = _reliability_rows(cal)
        return {
            "task": self.task,
            "rows": len(rows),
            "accuracy": self.result["accuracy"],
            **_calibration_cells(cal),
            "file": self.path,
            "tables": tables,
        }


def _calibration_cells(cal: Any) -> dict[str, Any]:
    """Beside an accuracy: wrong claims at the threshold (95 % interval), ECE, Brier."""
    if not cal:
        return {}
    from tacticli.beliefs.calibration import format_rate

    out = {f"wrong@{cal.get('threshold', 0.98):g} [95% CI]": format_rate(cal)}
    for key in ("ece", "brier"):
        if cal.get(key) is not None:
            out[key] = round(float(cal[key]), 4)
    return out


def _reliability_rows(cal: Any) -> list[dict[str, Any]]:
    r = cal["reliability"]
    return [
        {"confidence": f"{lo:.1f}-{hi:.1f}", "trials": n, "mean_confidence": round(c, 4),
         "accuracy": round(a, 4)}
        for lo, hi, n, c, a in zip(
            r["bin_low"], r["bin_high"], r["count"], r["confidence"], r["accuracy"], strict=True
        )
    ]  # fmt: skip


@dataclass(frozen=True)
class Evaluations:
    evaluations: tuple[Any, ...]

    def summary(self) -> dict[str, Any]:
        rows = [
            {
                "task": e.task,
                "best_pair": e.best.pair,
                "best_accuracy": round(e.best.accuracy, 4),
                "mean_accuracy": round(e.mean_accuracy, 4),
                "chance": round(e.chance, 4),
                "protocol": f"{e.folds}-fold over trials" if e.folds else "Table I",
                "combinations": len(e.combinations),
                **_calibration_cells(e.best.calibration),
            }
            for e in self.evaluations
        ]
        tables = {"best-pair accuracy": rows}
        for e in self.evaluations:
            if e.best.calibration and "reliability" in e.best.calibration:
                name = f"reliability of {e.best.pair} ({e.task})"
                tables[name] = _reliability_rows(e.best.calibration)
        return {
            "results": rows,
            "tables": tables,
            "details": [e.as_dict() for e in self.evaluations],
        }


@dataclass(frozen=True)
class Replays:
    protocol: str
    results: tuple[Any, ...]
    path: str | None = None

    def summary(self) -> dict[str, Any]:
        tables: dict[str, list[dict[str, Any]]] = {}
        out: dict[str, Any] = {"protocol": self.protocol, "file": self.path, "results": []}
        for r in self.results:
            d = r.as_dict(runs=False)
            name = d.get("task") or "identify"
            tables[f"{self.protocol}: {name}"] = [_round_row(x) for x in d.get("summary", [])]
            if d.get("ratios"):
                tables[f"{self.protocol}: {name}, ratios"] = [_round_row(x) for x in d["ratios"]]
            if self.protocol == "identify":
                from tacticli.replay.identify import identify_calibration

                for policy, arm, cal in identify_calibration(r):
                    tables[f"{self.protocol}: {name}, reliability of {policy} ({arm})"] = (
                        _reliability_rows(cal)
                    )
            out["results"].append(d)
        out["tables"] = tables
        return out


def _round_row(row: dict[str, Any]) -> dict[str, Any]:
    return {
        k: (round(v, 4) if isinstance(v, float) else v)
        for k, v in row.items()
        if not isinstance(v, list | dict)
    }


@dataclass(frozen=True)
class Exploration:
    """A live exploration (an explore step): one row per presentation, how the session went
    (``LiveResult.summary``) and the session file (relative to the output folder)."""

    presentations: tuple[Any, ...]
    stats: Any
    path: str | None = None

    def summary(self) -> dict[str, Any]:
        rows = [
            {
                "presentation": r["presentation"],
                "truth": r.get("truth") or "",
                "claim": r.get("claim"),
                "p": round(float(r["max_posterior"]), 4),
                "movements": " ".join(r["movements"]),
            }
            for r in self.presentations
        ]
        return {**dict(self.stats), "file": self.path, "tables": {"presentations": rows[:20]}}
