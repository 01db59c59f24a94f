"""``tacticli replay coopt|identify``: offline exploration replays over many seeds (DESIGN §6)."""

from __future__ import annotations

import csv
import functools
import io
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import click

from tacticli.cli._common import (
    MAX_INFO_SAMPLES,
    FiniteFloatRange,
    OutputFile,
    echo_json,
    echo_table,
    json_option,
    model_options,
    progress,
    to_json,
)
from tacticli.cli.encode import is_table, load_input
from tacticli.cli.viz import VizTarget, viz_options
from tacticli.errors import InputError
from tacticli.features import read_table
from tacticli.fileio import write_pair
from tacticli.parallel import BACKENDS, check_settings, runner
from tacticli.replay import (
    COOPT_POLICIES,
    IDENTIFY_POLICIES,
    LEARN,
    SWEEPS,
    check_iterations,
    jsonable,
    prepare_coopt,
    prepare_identify,
    replay_coopt,
    replay_identify,
    replay_identify_folds,
)
from tacticli.replay.folds import pooled_identify


def _parallel_options(f: Callable[..., Any]) -> Callable[..., Any]:
    f = click.option(
        "--scheduler",
        default=None,
        help="Dask scheduler address (tcp://host:8786); implies --backend dask.",
    )(f)
    f = click.option(
        "--backend",
        type=click.Choice(BACKENDS),
        default=None,
        help="sequential (jobs 1), loky (local processes), threading, or dask.",
    )(f)
    f = click.option(
        "--jobs",
        "-j",
        type=int,
        default=1,
        show_default=True,
        help="Local worker processes (-1: all cores).",
    )(f)
    return f


def _runs_option(default: int) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """``--runs N`` (replays per policy, each on its own seed spawned from ``--seed``) and
    ``--seed``, the root seed; the old ``--seeds`` still works but is hidden: beside ``--seed``
    it read as a seed, not a count."""

    def decorate(f: Callable[..., Any]) -> Callable[..., Any]:
        f = click.option(
            "--seed",
            type=click.IntRange(min=0),
            default=0,
            show_default=True,
            help="Root seed: each run's seed is spawned from it (numpy SeedSequence).",
        )(f)

        @functools.wraps(f)
        def wrapper(*args: Any, runs: int, seeds_alias: int | None, **kw: Any) -> Any:
            return f(*args, seeds=runs if seeds_alias is None else seeds_alias, **kw)

        wrapper = click.option(
            "--seeds", "seeds_alias", type=click.IntRange(1), default=None, hidden=True
        )(wrapper)
        return click.option(
            "--runs",
            type=click.IntRange(1),
            default=default,
            show_default=True,
            help="Replays per policy, each on its own seed drawn from --seed.",
        )(wrapper)

    return decorate


def _info_samples_option(f: Callable[..., Any]) -> Callable[..., Any]:
    return click.option(
        "--info-samples",
        type=click.IntRange(1, MAX_INFO_SAMPLES),
        default=64,
        show_default=True,
        help="Monte Carlo draws per class for the infogain policy.",
    )(f)


def _output_options(f: Callable[..., Any]) -> Callable[..., Any]:
    f = click.option(
        "--table-format",
        type=click.Choice(["parquet", "csv"]),
        default="parquet",
        show_default=True,
        help="Format of the per-iteration / per-presentation table written next to -o.",
    )(f)
    f = click.option(
        "-o",
        "--output",
        type=OutputFile(),
        default=None,
        help="Results file (.json); the long table goes beside it.",
    )(f)
    return f


def _side_table(output: Path, kind: str, fmt: str) -> Path:
    stem = output.name[: -len(output.suffix)] if output.suffix else output.name
    return output.with_name(f"{stem}.{kind}.{fmt}")


def _check_output(output: str | None) -> None:
    if output is not None and Path(output).suffix.lower() != ".json":
        raise InputError(
            "expected a results file name ending in .json", path=output, field="--output"
        )


def _write(
    output: str, payload: dict[str, Any], rows: Sequence[dict[str, Any]], kind: str, fmt: str
) -> list[Path]:
    out = Path(output)
    out.parent.mkdir(parents=True, exist_ok=True)
    side = _side_table(out, kind, fmt)
    payload = {**payload, "table": side.name}
    if fmt == "parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq

        sink = pa.BufferOutputStream()
        pq.write_table(pa.Table.from_pylist(list(rows)), sink)
        table = sink.getvalue().to_pybytes()
    else:
        buf = io.StringIO(newline="")
        if rows:
            w = csv.DictWriter(buf, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        table = buf.getvalue().encode("utf-8")
    # both atomically, the results file last: it names the table
    write_pair([(side, table), (out, (to_json(jsonable(payload)) + "\n").encode("utf-8"))])
    return [out, side]


def _ci(row: dict[str, Any], key: str, lo: str, hi: str, digits: int = 1) -> str:
    return f"{row[key]:.{digits}f} [{row[lo]:.{digits}f}, {row[hi]:.{digits}f}]"


@click.group()
def replay() -> None:
    """Replay explorations offline on recorded trials and compare policies over seeds.

    \b
    tacticli replay coopt scimeca.features.parquet --task texture --runs 50 -o texture.json
    tacticli replay identify xu.features.parquet --train-session day1 --correct-session day2 \\
        --test-session day3
    """


@replay.command()
@click.argument("table", type=click.Path(dir_okay=False))
@click.option(
    "--task",
    "tasks",
    multiple=True,
    required=True,
    help="Task whose classes to separate; repeatable.",
)
@click.option(
    "--policy",
    "policies",
    multiple=True,
    type=click.Choice(COOPT_POLICIES),
    help="Policy to replay; repeatable (default: bayes and systematic).",
)
@_runs_option(50)
@click.option(
    "--iterations",
    type=click.IntRange(1),
    default=None,
    help="Iterations per replay (default: until every pair is exhausted).",
)
@click.option(
    "--sweep",
    type=click.Choice(SWEEPS),
    default="shuffled",
    show_default=True,
    help="Systematic sweep order: drawn once per seed, or pair-id order.",
)
@_info_samples_option
@click.option(
    "--max-combinations",
    type=click.IntRange(1),
    default=None,
    help="Held-out combinations for the accuracy (default all).",
)
@click.option(
    "--tolerance",
    type=FiniteFloatRange(0, 1, max_open=True),
    default=0.0,
    show_default=True,
    help="Pairs within this accuracy of the best count as best pairs.",
)
@click.option(
    "--keep-beliefs",
    is_flag=True,
    help="Store the chosen pair's means and covariances per iteration.",
)
@model_options(" (per pair by cross-validation on the memory's own trials).")
@_parallel_options
@_output_options
@json_option
@viz_options
def coopt(
    table: str,
    tasks: tuple[str, ...],
    policies: tuple[str, ...],
    seeds: int,
    seed: int,
    iterations: int | None,
    sweep: str,
    info_samples: int,
    max_combinations: int | None,
    tolerance: float,
    keep_beliefs: bool,
    covariance: str,
    density: str,
    jobs: int,
    backend: str | None,
    scheduler: str | None,
    output: str | None,
    table_format: str,
    as_json: bool,
    viz: VizTarget,
) -> None:
    """Co-optimisation replay (Scimeca 2020, figure 7): how soon each policy finds the best pair.

    One trial per object under every pair forms the initial belief; each iteration the policy
    picks a pair and one more recorded trial per object joins it (without replacement). The best
    pair is the one with the highest full-data best-pair accuracy (tacticli evaluate).

    \b
    tacticli replay coopt scimeca.features.parquet --task texture \\
        --policy bayes --policy systematic --policy random --runs 50 --jobs 2 -o texture.json
    """
    _check_output(output)
    check_settings(jobs, backend, scheduler)
    policies = policies or ("bayes", "systematic")
    ft = read_table(table)
    results = []
    for task in tasks:
        data = prepare_coopt(
            ft,
            task,
            covariance=covariance,
            density=density,
            max_combinations=max_combinations,
            seed=seed,
            tolerance=tolerance,
        )
        check_iterations(data, iterations)
        with progress(None, length=len(policies) * seeds, label=f"coopt {task}") as bar:
            # a task is a seed: its runs of every policy
            run = runner(jobs, backend, scheduler, on_result=lambda r: bar.update(len(r)))
            results.append(
                replay_coopt(
                    data,
                    policies=policies,
                    n_seeds=seeds,
                    seed=seed,
                    iterations=iterations,
                    sweep=sweep,
                    n_info_samples=info_samples,
                    keep_beliefs=keep_beliefs,
                    runner=run,
                )
            )
    viz.log("coopt", "tacticli.viz.replay:log_coopt_results", results)
    summary = [row for r in results for row in r.summary]
    ratios = [row for r in results for row in r.ratios]
    written = []
    if output:
        payload = {"protocol": "coopt", "source": table, "tasks": [r.as_dict() for r in results]}
        rows = [row for r in results for row in r.iteration_rows()]
        written = _write(output, payload, rows, "iterations", table_format)
    if as_json:
        echo_json(
            jsonable(
                {
                    "protocol": "coopt",
                    "source": table,
                    "summary": summary,
                    "ratios": ratios,
                    "best_pairs": {r.data.task: r.data.best_pairs for r in results},
                    "written": [str(p) for p in written],
                }
            )
        )
        return
    for r in results:
        click.echo(
            f"task {r.data.task}: best pair {', '.join(r.data.best_pairs)} "
            f"(full-data accuracy {r.data.full_accuracy.max():.1%}, "
            f"{len(r.data.combos)} held-out combinations)"
        )
    echo_table(
        [
            {
                "task": s["task"],
                "policy": s["policy"],
                "seeds": s["seeds"],
                "iterations": s["iterations"],
                "found best [95% CI]": _ci(s, "found_best", "found_lo", "found_hi"),
                "found": f"{s['found_rate']:.0%}",
                "final best [95% CI]": _ci(s, "final_best", "final_lo", "final_hi"),
                "best accuracy": f"{s['final_accuracy']:.3f}",
            }
            for s in summary
        ]
    )
    if ratios:
        click.echo()
        echo_table(
            [
                {
                    "task": q["task"],
                    "ratio": q["ratio"],
                    "metric": q["metric"],
                    "value [95% CI]": f"{q['value']:.2f} [{q['lo']:.2f}, {q['hi']:.2f}]",
                }
                for q in ratios
            ]
        )
    click.echo("intervals: 95% percentile bootstrap over seeds (ratios paired by seed)")
    for p in written:
        click.echo(f"wrote {p}")


@replay.command()
@click.argument("table", type=click.Path(exists=True))
@click.option(
    "--encoder",
    type=click.Choice(["pca", "lda", "standard", "biotac"]),
    default=None,
    help="With trials (MCAP file or folder) and --folds: encode, fitted on each fold's "
    "training trials.",
)
@click.option("--components", default=2, show_default=True, help="PCA components (--encoder pca).")
@click.option(
    "--policy",
    "policies",
    multiple=True,
    type=click.Choice(IDENTIFY_POLICIES),
    help="Policy to replay; repeatable (default: bayes, random and fixed).",
)
@click.option("--train-session", default=None, help="Session whose trials form the memory.")
@click.option(
    "--correct-session",
    default=None,
    help="Session of the supervised correction (omit to skip it).",
)
@click.option("--test-session", default=None, help="Session of the validation (no learning).")
@click.option(
    "--folds",
    type=click.IntRange(2),
    default=None,
    help="One session is enough: stratified k-fold over each object's trials, memory from the "
    "other folds (instead of sessions).",
)
@click.option("--task", default=None, help="Identify a task's classes instead of the objects.")
@click.option(
    "--threshold",
    type=FiniteFloatRange(0, 1, min_open=True),
    default=0.98,
    show_default=True,
    help="Stop when the max posterior reaches it.",
)
@click.option(
    "--budget",
    type=click.IntRange(1),
    default=10,
    show_default=True,
    help="Most movements per identification.",
)
@click.option(
    "--n-train",
    type=click.IntRange(1),
    default=None,
    help="Training trials per object and movement (default 5; with --folds all of the other "
    "folds').",
)
@click.option(
    "--correct-presentations",
    type=click.IntRange(1),
    default=1,
    show_default=True,
    help="Correction presentations per object.",
)
@click.option(
    "--test-presentations",
    type=click.IntRange(1),
    default=None,
    help="Validation presentations per object (default 10; with --folds per fold, the object's "
    "test trials under a movement).",
)
@click.option(
    "--learn",
    type=click.Choice(LEARN),
    default="all",
    show_default=True,
    help="Correction: every presentation's movements join memory, or only after a wrong answer.",
)
@click.option(
    "--half-life",
    type=FiniteFloatRange(0, min_open=True),
    default=None,
    help="Forget: the training memory's weight halves every this many sessions.",
)
@click.option(
    "--no-uncorrected", is_flag=True, help="Skip the validation on the memory before correction."
)
@_info_samples_option
@_runs_option(10)
@model_options(" (per pair by cross-validation on the memory's own trials).")
@_parallel_options
@_output_options
@json_option
@viz_options
def identify(
    table: str,
    encoder: str | None,
    components: int,
    policies: tuple[str, ...],
    train_session: str | None,
    correct_session: str | None,
    test_session: str | None,
    folds: int | None,
    task: str | None,
    threshold: float,
    budget: int,
    n_train: int | None,
    correct_presentations: int,
    test_presentations: int | None,
    learn: str,
    half_life: float | None,
    no_uncorrected: bool,
    info_samples: int,
    seeds: int,
    seed: int,
    covariance: str,
    density: str,
    jobs: int,
    backend: str | None,
    scheduler: str | None,
    output: str | None,
    table_format: str,
    as_json: bool,
    viz: VizTarget,
) -> None:
    """Identification replay (Xu 2013): movements until the posterior passes the threshold.

    Memory from the training session; supervised correction on a later session (only the chosen
    movements' trials join memory); validation without learning, also on the uncorrected memory.
    With 5 training trials a plug-in Gaussian is overconfident under drift: --density student
    (posterior predictive) is what reaches 99 % on the simulated rig. One session is enough:
    --folds K replays by stratified k-fold over each object's trials instead of sessions.

    \b
    tacticli replay identify xu.features.parquet --policy bayes --policy random \\
        --threshold 0.98 --train-session day1 --correct-session day2 --test-session day3
    tacticli replay identify xu.features.parquet --train-session day1 --test-session day3 \\
        --backend dask --scheduler tcp://scheduler.example:8786
    tacticli replay identify phac2-hold.features.parquet --folds 5 --json
    """
    _check_output(output)
    check_settings(jobs, backend, scheduler)
    policies = policies or ("bayes", "random", "fixed")
    trials, enc = None, None
    if is_table(table):
        if encoder is not None:
            raise InputError("a features table is already encoded", field="--encoder")
        features = read_table(table)
    else:
        if encoder is None or folds is None:
            raise InputError(
                "trials (MCAP) are replayed by k-fold with an encoder fitted in each fold: give "
                "--folds K and --encoder (or a features table)",
                path=table,
                field="--encoder" if encoder is None else "--folds",
            )
        from tacticli.cli.evaluate import _encoder

        trials = load_input(table, {})
        enc = _encoder(encoder, components, task or "object", "first")
        features = None
    if features is not None:
        _check_protocol(features, train_session, test_session, correct_session, folds)
    elif train_session or test_session or correct_session:
        raise InputError("--folds pools the sessions: give sessions or --folds", field="--folds")
    common = {
        "policies": policies,
        "n_seeds": seeds,
        "seed": seed,
        "threshold": threshold,
        "budget": budget,
        "n_info_samples": info_samples,
    }
    # the data is checked before the progress bar opens: an error is then one line
    if trials is not None:
        data = trials
    elif folds is not None:
        data = pooled_identify(features, task=task, covariance=covariance, density=density)
    else:
        sessions = [train_session, test_session, *([correct_session] if correct_session else [])]
        data = prepare_identify(
            features, sessions=sessions, task=task, covariance=covariance, density=density
        )
    with progress(None, length=len(policies) * seeds * (folds or 1), label="identify") as bar:
        run = runner(jobs, backend, scheduler, on_result=lambda _r: bar.update(1))
        if folds is not None:
            result = replay_identify_folds(
                data,
                folds=folds,
                n_train=n_train,
                test_presentations=test_presentations,
                encoder=enc,
                task=task,
                covariance=covariance,
                density=density,
                runner=run,
                **common,
            )
        else:
            result = replay_identify(
                data,
                train_session=train_session,
                test_session=test_session,
                correct_session=correct_session,
                runner=run,
                n_train=5 if n_train is None else n_train,
                correct_presentations=correct_presentations,
                test_presentations=10 if test_presentations is None else test_presentations,
                learn=learn,
                half_life=half_life,
                compare_uncorrected=not no_uncorrected,
                **common,
            )
    viz.log("identify", "tacticli.viz.replay:log_identify", result)
    written = []
    if output:
        written = _write(
            output,
            {"source": table, **result.as_dict()},
            result.presentation_rows(),
            "presentations",
            table_format,
        )
    if as_json:
        echo_json(
            jsonable(
                {
                    "protocol": "identify",
                    "source": table,
                    **({"folds": folds} if folds else {}),
                    "summary": list(result.summary),
                    "written": [str(p) for p in written],
                }
            )
        )
        return
    echo_table(
        [
            {
                "policy": s["policy"],
                "arm": s["arm"],
                "runs": s["seeds"],
                "accuracy [95% CI]": (
                    f"{s['accuracy']:.1%} [{s['accuracy_lo']:.1%}, {s['accuracy_hi']:.1%}]"
                ),
                "movements [95% CI]": _ci(s, "movements", "movements_lo", "movements_hi", 2),
                "seconds": round(s["seconds"], 1),
                f"wrong >= {threshold:g} [95% CI]": _wrong(s),
                "ECE": f"{s['ece']:.3f}",
                "Brier": f"{s['brier']:.3f}",
            }
            for s in result.summary
        ]
    )
    where = (
        f"{folds}-fold over each object's trials ({seeds} seeds per fold)"
        if folds
        else f"validation on session {test_session}"
    )
    click.echo(
        f"{where}; intervals: 95% percentile bootstrap over runs, Clopper-Pearson for the "
        "wrong-claim rate"
    )
    for p in written:
        click.echo(f"wrote {p}")


def _wrong(s: dict[str, Any]) -> str:
    if not s["confident"]:
        return "0/0"
    return (
        f"{s['wrong_confident']}/{s['confident']} = {s['wrong_confident_rate']:.1%} "
        f"[{s['wrong_confident_lo']:.1%}, {s['wrong_confident_hi']:.1%}]"
    )


def _check_protocol(
    table: Any,
    train: str | None,
    test: str | None,
    correct: str | None,
    folds: int | None,
) -> None:
    """Sessions or folds, and a message that says which when neither is given."""
    sessions = sorted(set(table.session.tolist()))
    if folds is not None:
        if train or test or correct:
            raise InputError(
                "--folds pools the sessions: give sessions or --folds, not both", field="--folds"
            )
        return
    if train and test:
        return
    if len(sessions) == 1:
        raise InputError(
            f"the table has one session ({sessions[0]}): replay it by k-fold over its trials "
            "with --folds 5",
            path=table.source or None,
            field="--folds",
        )
    raise InputError(
        f"give --train-session and --test-session (sessions: {', '.join(sessions)}), or "
        "--folds K for k-fold over trials",
        path=table.source or None,
        field="--train-session" if not train else "--test-session",
    )


def _add_session() -> None:
    # `replay session` lives beside the live loop it audits (tacticli/cli/explore.py)
    from tacticli.cli.explore import session

    replay.add_command(session)


_add_session()
