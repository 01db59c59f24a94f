"""Many identification replays (:func:`replay_identify`, one per policy and seed) and their
summary: per phase accuracy, movements, confident claims and how often they were wrong, with
intervals over seeds and the claims' calibration."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from tacticli.choices import DEFAULT_COVARIANCE
from tacticli.errors import InputError
from tacticli.features import FeatureTable
from tacticli.replay.common import (
    Runner,
    jsonable,
    movement_name,
    sequential,
    spawn_seeds,
)
from tacticli.replay.identify.records import (
    IDENTIFY_POLICIES,
    IdentifyData,
    IdentifyRun,
    Presentation,
    prepare_identify,
)
from tacticli.replay.identify.run import _identify_task
from tacticli.replay.statistics import claim_calibration, mean_interval


def phase_metrics(presentations: Sequence[Presentation], classes: Sequence[str]) -> dict[str, Any]:
    """Accuracy, movements and seconds per identification, confident claims and how often they
    were wrong, and the confusion matrix (rows true class, columns claim) of some presentations."""
    n = len(presentations)
    K = len(classes)
    ci = {c: i for i, c in enumerate(classes)}
    conf = np.zeros((K, K), int)
    for p in presentations:
        conf[ci[p.truth], ci[p.claim]] += 1
    confident = [p for p in presentations if p.confident]
    wrong_conf = sum(not p.correct for p in confident)
    return {
        "presentations": n,
        "accuracy": float(np.mean([p.correct for p in presentations])) if n else float("nan"),
        "movements": float(np.mean([len(p.movements) for p in presentations]))
        if n
        else float("nan"),
        "seconds": float(np.mean([p.seconds for p in presentations])) if n else float("nan"),
        "confident": len(confident),
        "wrong_confident": wrong_conf,
        "wrong_confident_rate": wrong_conf / len(confident) if confident else float("nan"),
        "reused": int(sum(p.reused for p in presentations)),
        "confusion": conf.tolist(),
    }


@dataclass(frozen=True)
class IdentifyResult:
    data: IdentifyData
    policies: tuple[str, ...]
    runs: tuple[IdentifyRun, ...]
    options: Mapping[str, Any]
    seed: int
    summary: tuple[dict[str, Any], ...] = ()

    def presentation_rows(self) -> list[dict[str, Any]]:
        return [
            {"policy": r.policy, "seed": r.seed, **({} if r.fold is None else {"fold": r.fold}),
             **p.as_dict()}
            for r in self.runs
            for p in r.presentations
        ]  # fmt: skip

    def as_dict(self, runs: bool = True) -> dict[str, Any]:
        d = self.data
        out: dict[str, Any] = {
            "protocol": "identify",
            "task": d.task or "object",
            "classes": list(d.classes),
            "movements": [movement_name(m) for m in d.movements],
            "durations_s": dict(
                zip((movement_name(m) for m in d.movements), d.durations.tolist(), strict=True)
            ),
            "covariance": d.covariance,
            "density": d.density,
            "seed": self.seed,
            "n_seeds": len({r.seed for r in self.runs}),
            "options": dict(self.options),
            "interval": "95% percentile bootstrap of the mean over seeds",
            "summary": list(self.summary),
        }
        if runs:
            out["runs"] = [
                {
                    "policy": r.policy,
                    "seed": r.seed,
                    **({} if r.fold is None else {"fold": r.fold}),
                    "phases": {
                        f"{a}/{ph}": phase_metrics(r.of(a, ph), d.classes)
                        for a, ph in dict.fromkeys((p.arm, p.phase) for p in r.presentations)
                    },
                }
                for r in self.runs
            ]
        return jsonable(out)


def summarize_identify(
    data: IdentifyData, runs: Sequence[IdentifyRun], policies: Sequence[str]
) -> list[dict[str, Any]]:
    """Rows per (policy, arm) on the validation phase: per-seed metrics averaged, 95 % intervals,
    and, pooled over seeds, the confusion matrix and the calibration of the final posteriors
    (:func:`tacticli.replay.statistics.claim_calibration`: the wrong-claim rate at the
    threshold with its exact (Clopper-Pearson) interval, ECE, Brier score)."""
    rows = []
    for pol in policies:
        rs = [r for r in runs if r.policy == pol]
        arms = list(dict.fromkeys(p.arm for r in rs for p in r.presentations if p.phase == "test"))
        for arm in arms:
            per = [phase_metrics(r.of(arm, "test"), data.classes) for r in rs]
            acc = mean_interval([m["accuracy"] for m in per])
            mov = mean_interval([m["movements"] for m in per])
            sec = mean_interval([m["seconds"] for m in per])
            allp = [p for r in rs for p in r.of(arm, "test")]
            pooled = phase_metrics(allp, data.classes)
            cal = _calibration(allp, data.classes)
            corr = [
                phase_metrics(r.of(arm, "correct"), data.classes)
                for r in rs
                if r.of(arm, "correct")
            ]
            rows.append(
                {
                    "policy": pol,
                    "arm": arm,
                    "seeds": len(rs),
                    "presentations": pooled["presentations"],
                    "accuracy": acc[0],
                    "accuracy_lo": acc[1],
                    "accuracy_hi": acc[2],
                    "movements": mov[0],
                    "movements_lo": mov[1],
                    "movements_hi": mov[2],
                    "seconds": sec[0],
                    "seconds_lo": sec[1],
                    "seconds_hi": sec[2],
                    "confident": pooled["confident"],
                    "wrong_confident": pooled["wrong_confident"],
                    "wrong_confident_rate": pooled["wrong_confident_rate"],
                    "wrong_confident_lo": cal["wrong_claim_lo"],
                    "wrong_confident_hi": cal["wrong_claim_hi"],
                    "ece": cal["ece"],
                    "brier": cal["brier"],
                    "correction_accuracy": float(np.mean([m["accuracy"] for m in corr]))
                    if corr
                    else float("nan"),
                    "reused": pooled["reused"],
                    "confusion": pooled["confusion"],
                }
            )
    return rows


def _calibration(presentations: Sequence[Presentation], classes: Sequence[str]) -> dict[str, Any]:
    """Calibration of the presentations' final posteriors; a claim is a stop at the threshold."""
    ci = {c: i for i, c in enumerate(classes)}
    post = np.array([p.posteriors[-1] for p in presentations]).reshape(-1, len(classes))
    return claim_calibration(
        post,
        [ci[p.truth] for p in presentations],
        claimed=[p.confident for p in presentations],
    )


def replay_identify(
    table: FeatureTable | IdentifyData,
    policies: Sequence[str] = ("bayes", "random"),
    n_seeds: int = 10,
    *,
    train_session: str,
    test_session: str,
    correct_session: str | None = None,
    task: str | None = None,
    seed: int = 0,
    covariance: str = DEFAULT_COVARIANCE,
    density: str = "gaussian",
    runner: Runner | None = None,
    **options: Any,
) -> IdentifyResult:
    """Identification replays of every policy over ``n_seeds`` seeds, summarised.

    ``options`` go to :func:`identify_run` (``n_train``, ``correct_presentations``,
    ``test_presentations``, ``threshold``, ``budget``, ``learn``, ``half_life``,
    ``compare_uncorrected``, ``n_info_samples``).
    """
    bad = [p for p in policies if p not in IDENTIFY_POLICIES]
    if bad or not policies:
        raise InputError(
            f"expected policies among {IDENTIFY_POLICIES}, got {list(policies)}", field="policy"
        )
    sessions = [train_session, test_session] + (
        [correct_session] if correct_session is not None else []
    )
    if isinstance(table, IdentifyData):
        data = table
    else:
        data = prepare_identify(
            table, sessions=sessions, task=task, covariance=covariance, density=density
        )
    opts = {
        "train_session": str(train_session),
        "test_session": str(test_session),
        "correct_session": None if correct_session is None else str(correct_session),
        **options,
    }
    seeds = spawn_seeds(seed, n_seeds)
    tasks = [(data, pol, s, i, opts) for pol in policies for i, s in enumerate(seeds)]
    runs = (runner or sequential)(_identify_task, tasks)
    summary = summarize_identify(data, runs, policies)
    return IdentifyResult(
        data=data,
        policies=tuple(policies),
        runs=tuple(runs),
        options=opts,
        seed=seed,
        summary=tuple(summary),
    )


def identify_calibration(result: IdentifyResult) -> list[tuple[str, str, dict[str, Any]]]:
    """(policy, arm, calibration) per summary row: the reliability bins of the validation
    presentations of every run (final max posterior against whether the claim was right) and
    the row's wrong-claim rate at the threshold (a claim is a stop there), ECE and Brier."""
    from tacticli.beliefs.calibration import reliability

    threshold = float(result.options.get("threshold", 0.98))
    out = []
    for s in result.summary:
        ps = [
            p
            for r in result.runs
            if r.policy == s["policy"]
            for p in r.presentations
            if p.arm == s["arm"] and p.phase == "test"
        ]
        cal = {
            "threshold": threshold,
            "claims": s["confident"],
            "wrong_claims": s["wrong_confident"],
            "wrong_claim_rate": s["wrong_confident_rate"],
            "wrong_claim_lo": s["wrong_confident_lo"],
            "wrong_claim_hi": s["wrong_confident_hi"],
            "ece": s["ece"],
            "brier": s["brier"],
            "reliability": reliability([p.max_posterior for p in ps], [p.correct for p in ps]),
        }
        out.append((s["policy"], s["arm"], cal))
    return out
