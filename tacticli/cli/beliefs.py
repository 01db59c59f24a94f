"""``tacticli fit``, ``rank``, ``classify``: beliefs from a features table, rankings, posteriors."""

from __future__ import annotations

from typing import Any

import click

from tacticli.choices import CALIBRATIONS
from tacticli.cli._common import (
    MAX_INFO_SAMPLES,
    FiniteFloatRange,
    OutputFile,
    echo_json,
    echo_table,
    json_option,
    model_options,
)
from tacticli.cli.encode import (
    encode_with,
    filter_options,
    is_table,
    load_input,
    saved_encoder,
)
from tacticli.cli.viz import VizTarget, viz_options
from tacticli.errors import FormatError, InputError

# numpy and the library (beliefs, explore, features) are imported inside the commands: `rank
# --help` and `fit --help` then start in a tenth of a second (benchmarks/run_all.py, target 6).


def _table(path: str, filters: dict[str, Any]):
    from tacticli.features import not_a_table_message

    if not is_table(path):
        raise InputError(not_a_table_message(path), path=path)
    return load_input(path, filters)


def _assignments(values: tuple[str, ...], option: str, cast=float) -> dict[str, Any]:
    out = {}
    for v in values:
        key, sep, val = v.rpartition("=")
        if not sep or not key:
            raise InputError(f"expected NAME=VALUE, got {v!r}", field=option)
        try:
            out[key] = cast(val)
        except ValueError:
            raise InputError(f"expected a number after '=', got {v!r}", field=option) from None
    return out


@click.command()
@click.argument("table", type=click.Path(exists=True, dir_okay=False))
@click.option("--task", required=True, help="Label column whose classes the beliefs separate.")
@click.option(
    "-o",
    "--output",
    required=True,
    type=OutputFile(suffixes=(".json", ".npz")),
    help="Beliefs file to write: .json, or .npz (binary, ~10x faster to read for large sets).",
)
@model_options(
    ": per pair the best of those and Student-t, by cross-validation on the training trials."
)
@click.option(
    "--calibration",
    type=click.Choice(CALIBRATIONS),
    default="temperature",
    show_default=True,
    help="temperature: per pair a cross-validated temperature on the log-likelihoods, so that "
    "claims at posterior p are right about p of the time; none: the raw posteriors.",
)
@click.option(
    "--shrinkage",
    type=FiniteFloatRange(0, 1),
    default=None,
    help="Fixed shrinkage (default Ledoit-Wolf).",
)
@click.option(
    "--reg",
    type=FiniteFloatRange(0),
    default=1e-6,
    show_default=True,
    help="Ridge, relative to scale.",
)
@click.option(
    "--half-life",
    type=FiniteFloatRange(0, min_open=True),
    default=None,
    help="Forget old sessions: weight 0.5**(age/half-life), age in sessions back from the newest.",
)
@filter_options
@json_option
@viz_options
def fit(
    table: str,
    task: str,
    output: str,
    covariance: str,
    density: str,
    calibration: str,
    shrinkage: float | None,
    reg: float,
    half_life: float | None,
    as_json: bool,
    viz: VizTarget,
    **filters: Any,
) -> None:
    """Fit one class-conditional belief per (movement, morphology) pair and save it.

    \b
    tacticli fit scimeca.features.parquet --task texture -o texture.beliefs.json
    tacticli fit xu.features.csv --task object --density student --half-life 2 -o xu.beliefs.json
    """
    import numpy as np

    from tacticli.beliefs import fit_table, write_beliefs

    ft = _table(table, filters)
    beliefs = fit_table(
        ft,
        task,
        half_life=half_life,
        covariance=covariance,
        density=density,
        calibration=calibration,
        shrinkage=shrinkage,
        reg=reg,
    )
    durations = ft.durations(beliefs.pairs_.tolist())
    write_beliefs(
        output,
        beliefs,
        task=task,
        source=str(table),
        durations_s=durations,
        encoder=ft.encoder,
        fingerprint=ft.fingerprint,
    )
    viz.log("fit", "tacticli.viz.beliefs:log_fit", ft, task, beliefs)
    counts = beliefs.counts_
    choice, temp, scores = beliefs.choice_, beliefs.temperature_, beliefs.cv_scores_
    rows = [
        {
            "pair": p,
            "dims": int(d),
            "trials": int(c.sum()),
            "classes": int((c > 0).sum()),
            "min_per_class": int(c.min()),
            "density": choice[p],
            "temperature": temp[p],
            "cv_log_p": scores[p].get(choice[p]),
            "cv_scores": scores[p],
        }
        for p, d, c in zip(beliefs.pairs_.tolist(), beliefs.n_features_, counts, strict=True)
    ]
    if as_json:
        echo_json(
            {"output": output, "task": task, "classes": beliefs.classes_.tolist(), "pairs": rows}
        )
        return
    cols = ["pair", "dims", "trials", "classes", "min_per_class", "density", "temperature"]
    cols += ["cv_log_p"] if any(r["cv_log_p"] is not None for r in rows) else []
    if covariance == "auto":  # every candidate's score beside the chosen one
        cands = list(next(iter(scores.values()), {}))
        for r in rows:
            r.update({f"cv_{c}": r["cv_scores"].get(c) for c in cands})
        cols += [f"cv_{c}" for c in cands]
    echo_table(rows, cols)
    if "cv_log_p" in cols:
        click.echo(
            "\ncv_*: cross-validated mean log-probability of the true class per training trial "
            f"(higher is better; chance is {-np.log(len(beliefs.classes_)):.3g})"
        )
    click.echo(f"{len(rows)} pairs, classes {', '.join(map(str, beliefs.classes_))} -> {output}")


@click.command()
@click.argument("beliefs_file", type=click.Path(exists=True, dir_okay=False))
@click.option("--prior", multiple=True, help="CLASS=P (repeatable; default uniform; normalised).")
@click.option(
    "--priors",
    "priors_file",
    type=click.Path(exists=True, dir_okay=False),
    help="JSON prior: {class: p}, a list in class order, {classes, posterior}, or one-row "
    "`classify --json` output (e.g. the current posterior).",
)
@click.option(
    "--sampled",
    multiple=True,
    help="PAIR=N: times the pair was already sampled (biased benefit; default 1).",
)
@click.option(
    "--info-samples",
    type=click.IntRange(0, MAX_INFO_SAMPLES),
    default=0,
    show_default=True,
    help="Monte Carlo draws per class for the expected information gain (0 = skip).",
)
@click.option(
    "--seed", type=click.IntRange(0), default=0, show_default=True, help="Seed for --info-samples."
)
@click.option("--top", type=click.IntRange(1), default=None, help="Show only the best N pairs.")
@json_option
@viz_options
def rank(
    beliefs_file: str,
    prior: tuple[str, ...],
    priors_file: str | None,
    sampled: tuple[str, ...],
    info_samples: int,
    seed: int,
    top: int | None,
    as_json: bool,
    viz: VizTarget,
) -> None:
    """Rank pairs by how well they separate the classes (Bhattacharyya confusion, best first).

    b_hat is Scimeca's unbiased benefit (eq. 9), b_biased the discounted one (eq. 10), u Xu's
    predicted uncertainty (1 - b_hat), per_second the benefit above chance per second of robot time.

    \b
    tacticli rank texture.beliefs.json --top 5
    tacticli rank xu.beliefs.json --prior copper=0.5 --prior wood=0.5 --info-samples 500 --json
    tacticli rank xu.beliefs.json --priors posterior.json --json
    """
    import numpy as np

    from tacticli.beliefs import read_beliefs, read_prior
    from tacticli.explore import rank as rank_pairs

    beliefs, meta = read_beliefs(beliefs_file)
    if prior and priors_file:
        raise InputError("give --prior or --priors, not both", field="--priors")
    pr = _assignments(prior, "--prior") or None
    if priors_file:
        pr = read_prior(priors_file, beliefs.classes_)
    n = None
    if sampled:
        given = _assignments(sampled, "--sampled")
        unknown = sorted(set(given) - set(beliefs.pairs_.tolist()))
        if unknown:
            raise InputError(
                f"unknown pair(s) {unknown}; the beliefs have {beliefs.pairs_.tolist()}",
                field="--sampled",
            )
        n = {p: 1.0 for p in beliefs.pairs_.tolist()} | given
    durations = meta.get("durations_s") or {}
    dur = durations if durations and all(p in durations for p in beliefs.pairs_.tolist()) else None
    ranked = rank_pairs(
        beliefs,
        prior=pr,
        n_sampled=n,
        durations_s=dur,
        rng=np.random.default_rng(seed),
        n_info_samples=info_samples,
    )
    ranked = ranked[:top] if top else ranked
    log = "tacticli.viz.beliefs:log_ranking"
    viz.log("rank", log, ranked, classes=beliefs.classes_, beliefs=beliefs)
    if as_json:
        echo_json(
            {
                "beliefs": beliefs_file,
                "task": meta.get("task"),
                "classes": beliefs.classes_.tolist(),
                "ranking": [r.to_dict() for r in ranked],
            }
        )
        return
    cols = ["rank", "pair", "b_hat", "b_biased", "u", "n"]
    cols += ["info_gain"] if info_samples else []
    cols += ["duration_s", "per_second"] if dur else []
    echo_table([{"rank": i + 1, **r.to_dict()} for i, r in enumerate(ranked)], cols)


@click.command()
@click.argument("beliefs_file", type=click.Path(exists=True, dir_okay=False))
@click.argument("source", type=click.Path(exists=True))
@click.option(
    "--per-object",
    is_flag=True,
    help="One posterior per object from all its trials (summed log-likelihoods).",
)
@click.option(
    "--using",
    type=click.Path(exists=True, dir_okay=False),
    help="Encode MCAP trials with the encoder saved with this features table "
    "(default: the one saved in the beliefs by `tacticli fit`).",
)
@filter_options
@json_option
@viz_options
def classify(
    beliefs_file: str,
    source: str,
    per_object: bool,
    using: str | None,
    as_json: bool,
    viz: VizTarget,
    **filters: Any,
) -> None:
    """Posterior class of each trial (or object) under saved beliefs.

    SOURCE is a features table, or an MCAP file or folder of new trials: those are encoded first
    with the encoder the training table carried (saved in the beliefs by `tacticli fit`).

    \b
    tacticli classify texture.beliefs.json new-trials.mcap
    tacticli classify texture.beliefs.json held-out.features.parquet --rrd classify.rrd
    tacticli classify xu.beliefs.json day2.features.csv --per-object --json
    """
    from tacticli.beliefs import classify_table, read_beliefs
    from tacticli.beliefs.calibration import format_rate

    beliefs, meta = read_beliefs(beliefs_file)
    table = _classify_input(source, filters, using, meta, beliefs_file)
    task = meta.get("task")
    result = classify_table(beliefs, table, task, per_object=per_object)
    viz.log("classify", "tacticli.viz.beliefs:log_classification", result, task)
    if as_json:
        echo_json({"beliefs": beliefs_file, "table": source, "task": task, **result})
        return
    rows = [
        {
            **r,
            "pairs": ",".join(r["pairs"]) if len(r["pairs"]) <= 3 else f"{len(r['pairs'])} pairs",
            "true": r["true"] or "",
        }
        for r in result["rows"]
    ]
    echo_table(rows, ["id", "pairs", "true", "predicted", "p"])
    if result["accuracy"] is not None:
        scored = sum(r["true"] is not None for r in result["rows"])
        what = "objects" if per_object else "trials"
        click.echo(f"\naccuracy {result['accuracy']:.4g} over {scored} labelled {what}")
        cal = result["calibration"]
        brier = "" if cal["brier"] is None else f", Brier {cal['brier']:.3g}"
        click.echo(
            f"wrong claims at p >= {cal['threshold']:g}: {format_rate(cal)} (95 % CI); "
            f"ECE {cal['ece']:.3g}{brier}"
        )
        from tacticli.tables import confusion_counts, confusion_rows

        counts = confusion_counts(result["rows"], result["classes"])
        click.echo("confusion (rows: true class, columns: predicted):")
        echo_table(confusion_rows(counts, result["classes"]))


def _classify_input(
    source: str, filters: dict[str, Any], using: str | None, meta: dict, beliefs_file: str
):
    """A features table as it is, or MCAP trials encoded with the training table's encoder."""
    from tacticli.features import FeatureTable, check_encoding

    data = load_input(source, filters)
    if isinstance(data, FeatureTable) and using is None:
        warning = check_encoding(data, meta, beliefs_file)
        if warning:
            click.echo(warning, err=True)
        return data
    if using is not None:
        encoder = saved_encoder(using)
    elif meta.get("encoder"):
        from tacticli.encode import encoder_from_dict

        try:
            encoder = encoder_from_dict(meta["encoder"])
        except Exception as exc:  # a hand-edited or foreign file: say where, not a traceback
            raise FormatError(
                f"not a saved encoder ({exc}); pass --using TABLE instead",
                path=beliefs_file,
                field="meta.encoder",
            ) from None
    else:
        raise InputError(
            "these beliefs carry no encoder (fitted on a table without one); "
            "pass --using TABLE, or encode the trials first",
            path=beliefs_file,
            field="meta.encoder",
        )
    table = encode_with(encoder, data, fit=False)
    if using is not None:  # the beliefs' own encoder agrees by construction
        check_encoding(table, meta, beliefs_file)
    return table
