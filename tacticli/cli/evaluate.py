"""``tacticli evaluate``: best-pair accuracy per task (DESIGN §6, Scimeca Table I)."""

from __future__ import annotations

from typing import Any

import click
import numpy as np

from tacticli.cli._common import echo_json, echo_table, json_option, progress
from tacticli.cli.encode import filter_options, is_table, load_input
from tacticli.cli.viz import VizTarget, viz_options
from tacticli.errors import InputError
from tacticli.evaluate import PROTOCOL, best_pair_accuracy, n_combinations
from tacticli.features import META_COLUMNS, FeatureTable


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
@click.option(
    "--covariance",
    type=click.Choice(["full", "diag", "pooled", "shrunk"]),
    default="full",
    show_default=True,
    help="Class covariance: full, diag, pooled (one for all classes), shrunk (Ledoit-Wolf).",
)
@click.option(
    "--density",
    type=click.Choice(["gaussian", "student"]),
    default="gaussian",
    show_default=True,
    help="Class density: gaussian (plug-in) or student (posterior predictive, for few trials).",
)
@click.option(
    "--max-combinations",
    type=click.IntRange(1),
    default=None,
    help="Evaluate a random subset of the held-out combinations.",
)
@click.option(
    "--seed",
    type=click.IntRange(0),
    default=0,
    show_default=True,
    help="Seed for --max-combinations.",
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
    seed: int,
    as_json: bool,
    viz: VizTarget,
    **filters: Any,
) -> None:
    """Best-pair accuracy: train on all but one object per class, test on the held-out objects.

    Every combination of held-out objects (one per class) is evaluated and averaged.

    \b
    tacticli evaluate scimeca.features.parquet --task texture
    tacticli evaluate scimeca-exp1.mcap --encoder pca --task texture --json   # PCA fit per split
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
        echo_json({"source": source, "protocol": PROTOCOL, "tasks": [r.as_dict() for r in results]})
        return
    for i, r in enumerate(results):
        if i:
            click.echo()
        click.echo(
            f"task {r.task}: classes "
            + ", ".join(f"{c} ({len(o)} objects)" for c, o in r.objects.items())
        )
        echo_table(
            [
                {
                    "pair": s.pair,
                    "accuracy": s.accuracy,
                    "std": s.std,
                    "n_test": s.n_test,
                    "n_train": s.n_train,
                }
                for s in r.scores
            ]
        )
        click.echo(
            f"best {r.best.pair} {r.best.accuracy:.1%}, mean over {len(r.scores)} pairs "
            f"{r.mean_accuracy:.1%} (chance {r.chance:.0%}); {len(r.combinations)} of "
            f"{r.n_combinations_total} held-out combinations; "
            f"encoding: {r.encoding}"
        )
        for note in r.notes:
            click.echo(f"note: {note}")
