"""Accuracy and calibration of every covariance choice and of ``auto``, side by side.

Data: phac2-hold (6 objects x 10 HOLD trials) through ``import phac`` and ``encode biotac
--features rich`` (32 features), in three copies: as encoded; in raw units (each column times
10**U(-3, 5), the issue's raw-units copy); and raw units plus 20 pure-noise columns (also in
random units). Protocol: stratified 5-fold over each object's trials
(:func:`tacticli.evaluate.assign_kfold`), beliefs fitted on each fold's training trials only,
the task ``object``, repeated over ``REPEATS`` fold assignments (seeds) and pooled: 60 trials
give at most 60 claims, and even none wrong leaves a 95 % upper bound of 6 %; the pooled
interval treats the repeats' predictions of one trial as independent (they are not: read it as
optimistic). Per setting: accuracy, the wrong-claim rate at posterior >= 0.98 with its
95 % Clopper-Pearson interval, ECE, Brier score, and the median time of one ``fit`` on all
60 trials. Fit times are ratios to ``full`` measured in the same run.

    python benchmarks/bench_calibration.py            # TACTICLI_SHARED locates the data
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np
from _harness import print_table, timeit_median

from tacticli.beliefs import PairBeliefs
from tacticli.beliefs.calibration import calibration_summary, format_rate
from tacticli.evaluate import assign_kfold
from tacticli.features import FeatureTable, read_table
from tacticli.paths import datasets_dir

SETTINGS = [
    ("auto (default)", {"covariance": "auto"}),
    ("auto, uncalibrated", {"covariance": "auto", "calibration": "none"}),
    ("full", {"covariance": "full"}),
    ("full, uncalibrated", {"covariance": "full", "calibration": "none"}),
    ("diag", {"covariance": "diag"}),
    ("pooled", {"covariance": "pooled"}),
    ("pooled, uncalibrated", {"covariance": "pooled", "calibration": "none"}),
    ("shrunk", {"covariance": "shrunk"}),
    ("student", {"covariance": "full", "density": "student"}),
    ("student-diag", {"covariance": "diag", "density": "student"}),
]
FOLDS = 5
REPEATS = 4
THRESHOLD = 0.98


def phac_table() -> FeatureTable:
    from click.testing import CliRunner

    from tacticli.cli.main import cli

    src = datasets_dir() / "phac2-hold"
    tmp = Path(tempfile.mkdtemp(prefix="bench-calib-"))
    r = CliRunner()
    for args in (
        ["import", "phac", str(src), "-o", str(tmp / "phac.mcap")],
        ["encode", "biotac", str(tmp / "phac.mcap"), "--features", "rich", "-o",
         str(tmp / "phac.features.parquet")],
    ):  # fmt: skip
        res = r.invoke(cli, args)
        if res.exit_code != 0:
            sys.exit(res.output)
    return read_table(tmp / "phac.features.parquet")


def copies(t: FeatureTable) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(12)
    scale = 10.0 ** rng.uniform(-3, 5, t.X.shape[1])
    raw = t.X * scale
    noise = rng.normal(size=(len(t.X), 20)) * 10.0 ** rng.uniform(-3, 5, 20)
    return {
        "rich": t.X,
        "raw units": raw,
        "raw units + 20 noise": np.hstack([raw, noise]),
    }


def kfold(X: np.ndarray, y: np.ndarray, pair: np.ndarray, params: dict):
    classes = sorted(set(y.tolist()))
    posts = []
    for seed in range(REPEATS):
        fold = assign_kfold(pair, y, FOLDS, seed, "object")
        post = np.zeros((len(y), len(classes)))
        for f in range(FOLDS):
            te = fold == f
            b = PairBeliefs(classes=classes, **params).fit(X[~te], y[~te], pair[~te])
            post[te] = b.predict_proba(X[te], pair[te])
        posts.append(post)
    post = np.concatenate(posts)
    truth = np.tile(np.searchsorted(classes, y), REPEATS)
    correct = post.argmax(axis=1) == truth
    return calibration_summary(
        post.max(axis=1), correct, posterior=post, truth=truth, threshold=THRESHOLD
    ), post


def main() -> None:
    t = phac_table()
    y = np.asarray(t.object).astype(str)
    pair = np.asarray(t.pair).astype(str)
    rows, posts = [], {}
    for copy, X in copies(t).items():
        base = None
        for name, params in SETTINGS:
            cal, post = kfold(X, y, pair, params)
            posts[(copy, name)] = post

            def fit(X=X, params=params):
                return PairBeliefs(**params).fit(X, y, pair)

            sec = timeit_median(fit, repeat=3)
            base = sec if name == "full" else base
            b = fit()
            rows.append(
                {
                    "copy": copy,
                    "setting": name,
                    "chosen": ",".join(sorted(set(b.choice_.values()))),
                    "T": round(float(np.mean(list(b.temperature_.values()))), 2),
                    "accuracy": cal["accuracy"],
                    f"wrong@{THRESHOLD:g} [95% CI] of claims": format_rate(cal),
                    "ECE": cal["ece"],
                    "Brier": cal["brier"],
                    "fit_s": sec,
                }
            )
    for r in rows:  # ratio to full of the same copy, measured in this run
        full = next(q for q in rows if q["copy"] == r["copy"] and q["setting"] == "full")
        r["fit_vs_full"] = r["fit_s"] / full["fit_s"]
    print_table(
        f"phac2-hold, object task, stratified {FOLDS}-fold over trials x {REPEATS} seeds", rows
    )
    same = max(
        float(np.max(np.abs(posts[("rich", n)] - posts[("raw units", n)]))) for n, _ in SETTINGS
    )
    print(f"\nlargest posterior difference, rich vs raw-units copy (any setting): {same:.2e}")
    best = max(r["accuracy"] for r in rows if r["copy"] == "rich")
    auto = next(r for r in rows if r["copy"] == "rich" and r["setting"] == "auto (default)")
    print(f"defaults vs best setting on the rich copy: {auto['accuracy']:.3f} vs {best:.3f}")


if __name__ == "__main__":
    main()
