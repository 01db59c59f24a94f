"""``tacticli evaluate``: best-pair accuracy per task (DESIGN §6, Scimeca Table I)."""

from __future__ import annotations

from typing import Any

import click
import numpy as np

from tacticli.cli._common import (
    FiniteFloatRange,
    echo_json,
    echo_table,
    json_option,
    model_options,
    progress,
)
from tacticli.cli.encode import filter_options, is_table, load_input
from tacticli.cli.viz import VizTarget, viz_options
from tacticli.errors import InputError
from tacticli.evaluate import best_pair_accuracy, kfold_accuracy, n_combinations
from tacticli.features import META_COLUMNS, FeatureTable
from tacticli.replay.common import jsonable


def _encoder(name: str | None, components: int, task: str, baseline: str) -> Any:
    if name is None:
        return None
    from tacticli.encode import BioTacFeatures, PairLDA, PairPCA, PairStandardizer

    if name == "pca":
        return PairPCA(n_components=components, baseline=baseline)
    if name == "lda":
        return PairLDA(task=task, baseline=baseline)
    if name == "standard":
        return PairStandardizer(baseline=baseline)
    return BioTacFeatures()


@click.command()
@click.argument("source", type=click.Path(exists=True))
@click.option(
    "--task",
    "tasks",
    multiple=True,
    help="Task (label) to evaluate; repeatable; default every task.",
)
@click.option(
    "--encoder",
    type=click.Choice(["pca", "lda", "standard", "biotac"]),
    default=None,
    help="With trials (MCAP file or folder): re-encode inside each split, fit on its "
    "training trials.",
)
@click.option(
    "--components", default=2, show_default=True, help="PCA components (with --encoder pca)."
)
@click.option(
    "--baseline",
    type=click.Choice(["first", "none"]),
    default="first",
    show_default=True,
    help="Frame baseline for --encoder pca/lda/standard.",
)
@model_options(" (per pair by cross-validation on each fold's training trials).")
@click.option(
    "--max-combinations",
    type=click.IntRange(1),
    default=None,
    help="Evaluate a random subset of the held-out combinations.",
)
@click.option(
    "--folds",
    type=click.IntRange(2),
    default=None,
    help="Stratified k-fold over trials instead of holding objects out (the task object "
    "always uses it: 5 folds unless given).",
)
@click.option(
    "--threshold",
    type=FiniteFloatRange(0, 1, min_open=True),
    default=0.98,
    show_default=True,
    help="With k-fold: the posterior at which a claim counts (wrong-claim rate).",
)
@click.option(
    "--seed",
    type=click.IntRange(0),
    default=0,
    show_default=True,
    help="Seed for --max-combinations and the folds.",
)
@filter_options
@json_option
@viz_options
def evaluate(
    source: str,
    tasks: tuple[str, ...],
    encoder: str | None,
    components: int,
    baseline: str,
    covariance: str,
    density: str,
    max_combinations: int | None,
    folds: int | None,
    threshold: float,
    seed: int,
    as_json: bool,
    viz: VizTarget,
    **filters: Any,
) -> None:
    """Best-pair accuracy: train on all but one object per class, test on the held-out objects.

    Every combination of held-out objects (one per class) is evaluated and averaged. The task
    object (identification) and --folds K use stratified k-fold over trials instead, and report
    calibration: the wrong-claim rate at --threshold with its 95% Clopper-Pearson interval,
    ECE, Brier.

    \b
    tacticli evaluate scimeca.features.parquet --task texture
    tacticli evaluate scimeca-exp1.mcap --encoder pca --task texture --json   # PCA fit per split
    tacticli evaluate phac2-hold.features.parquet --task object --folds 5 --json
    """
    if is_table(source) and encoder is not None:
        raise InputError(
            "a features table is already encoded; --encoder needs trials (MCAP)", field="--encoder"
        )
    if not is_table(source) and encoder is None:
        raise InputError(
            "trials need --encoder (pca, lda, standard or biotac) to be evaluated",
            path=source,
            field="--encoder",
        )
    data = load_input(source, filters)
    if not tasks:
        tasks = tuple(
            data.tasks
            if isinstance(data, FeatureTable)
            else sorted({k for t in data for k in t.labels} - set(META_COLUMNS))
        )
    if not tasks:
        raise InputError("no task labels to evaluate", path=source)
    results = []
    for task in tasks:
        k = folds or (5 if task == "object" else None)
        if k is not None:
            with progress(None, length=k, label=task) as bar:
                results.append(
                    kfold_accuracy(
                        data,
                        task,
                        folds=k,
                        encoder=_encoder(encoder, components, task, baseline),
                        covariance=covariance,
                        density=density,
                        seed=seed,
                        threshold=threshold,
                        progress=bar.update,
                    )
                )
            continue
        rng = np.random.default_rng(seed)
        with progress(None, length=n_combinations(data, task, max_combinations), label=task) as bar:
            results.append(
                best_pair_accuracy(
                    data,
                    task,
                    encoder=_encoder(encoder, components, task, baseline),
                    covariance=covariance,
                    density=density,
                    max_combinations=max_combinations,
                    rng=rng,
                    progress=bar.update,
                )
            )
    viz.log("evaluate", "tacticli.viz.beliefs:log_evaluations", results)
    if as_json:
        protocols = list(dict.fromkeys(r.protocol for r in results))
        echo_json(
            jsonable(
                {
                    "source": source,
                    "protocol": protocols[0] if len(protocols) == 1 else protocols,
                    "tasks": [r.as_dict() for r in results],
                }
            )
        )
        return
    for i, r in enumerate(results):
        if i:
            click.echo()
        click.echo(
            f"task {r.task}: classes "
            + ", ".join(f"{c} ({len(o)} objects)" for c, o in r.objects.items())
        )
        echo_table([_row(s, r.threshold) for s in r.scores])
        how = (
            f"{r.folds}-fold over trials"
            if r.folds
            else f"{len(r.combinations)} of {r.n_combinations_total} held-out combinations"
        )
        click.echo(
            f"best {r.best.pair} {r.best.accuracy:.1%}, mean over {len(r.scores)} pairs "
            f"{r.mean_accuracy:.1%} (chance {r.chance:.0%}); {how}; encoding: {r.encoding}"
        )
        for note in r.notes:
            click.echo(f"note: {note}")


def _row(s: Any, threshold: float | None) -> dict[str, Any]:
    row = {
        "pair": s.pair,
        "accuracy": s.accuracy,
        "std": s.std,
        "n_test": s.n_test,
        "n_train": s.n_train,
    }
    c = s.calibration
    if c is not None:
        row[f"wrong >= {threshold:g} [95% CI]"] = (
            f"{c['wrong_claims']}/{c['claims']} = {c['wrong_claim_rate']:.1%} "
            f"[{c['wrong_claim_lo']:.1%}, {c['wrong_claim_hi']:.1%}]"
            if c["claims"]
            else "0/0"
        )
        row["ECE"] = f"{c['ece']:.3f}"
        row["Brier"] = f"{c['brier']:.3f}"
    return row
