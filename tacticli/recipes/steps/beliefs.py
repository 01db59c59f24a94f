"""The steps on beliefs: ``fit``, ``rank`` and ``classify``."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from tacticli.choices import COVARIANCES, DEFAULT_COVARIANCE
from tacticli.errors import InputError, RecipeError
from tacticli.features import check_encoding, read_table
from tacticli.recipes.spec import (
    Option,
    RunContext,
    Step,
    StepKind,
    step_kind,
)
from tacticli.recipes.steps.common import (
    _COMMON,
    _logger,
    _name,
    _out,
    _table_of,
    _tasks,
    _trials_of,
    _write_json,
)
from tacticli.recipes.steps.results import Beliefs, Classification, Ranking, Table


def _log_fit(ctx: RunContext, step: Step, result: Beliefs) -> None:
    from tacticli.viz.beliefs import log_beliefs

    log_beliefs(ctx.sink, result.beliefs)


def _run_fit(ctx: RunContext, step: Step) -> Beliefs:
    from tacticli.beliefs import fit_table, write_beliefs

    table = _table_of(ctx, step)
    [task] = _tasks(ctx, step, table)
    beliefs = fit_table(
        table,
        task,
        covariance=ctx.param(step, "covariance"),
        density=ctx.param(step, "density"),
        half_life=ctx.param(step, "half_life"),
        calibration=ctx.param(step, "calibration"),
        shrinkage=ctx.param(step, "shrinkage"),
        reg=ctx.param(step, "reg"),
    )
    durations = table.durations(beliefs.pairs_.tolist())
    path = _out(ctx, step)
    if path is not None:
        write_beliefs(
            path,
            beliefs,
            task=task,
            source=step.params.get("input"),
            durations_s=durations,
            encoder=table.encoder,
            fingerprint=table.fingerprint,
        )
    return Beliefs(beliefs, task, durations, _name(step), table.encoder, table.fingerprint)


step_kind(
    StepKind(
        name="fit",
        log=_log_fit,
        help="Beliefs per pair (tacticli fit).",
        options={
            "input": Option("step|path", required=True),
            "task": Option("str", required=True),
            "covariance": Option("str", DEFAULT_COVARIANCE, choices=COVARIANCES),
            "density": Option("str", "gaussian", choices=("gaussian", "student")),
            "half_life": Option("float", None, min=0),
            "calibration": Option("str", "temperature", choices=("temperature", "none")),
            "shrinkage": Option("float", None, min=0, max=1),
            "reg": Option("float", 1e-6, min=0),
            **_COMMON,
        },
        run=_run_fit,
    )
)


def _beliefs_of(ctx: RunContext, step: Step, name: str) -> Beliefs:
    value = ctx.input(step, name)
    if isinstance(value, Path):
        from tacticli.beliefs import read_beliefs

        beliefs, meta = read_beliefs(value)
        durations = dict(meta.get("durations_s") or {})
        return Beliefs(
            beliefs,
            str(meta.get("task")),
            durations,
            str(value),
            meta.get("encoder"),
            meta.get("fingerprint"),
        )
    if not isinstance(value, Beliefs):
        raise RecipeError(f"{step.mark}: {step.id}.{name}: expected a fit step or beliefs file")
    return value


def _run_rank(ctx: RunContext, step: Step) -> Ranking:
    from tacticli.explore import rank

    value = _beliefs_of(ctx, step, "input")
    ranked = rank(
        value.beliefs,
        durations_s=value.durations_s or None,
        rng=np.random.default_rng(ctx.param(step, "seed")),
        n_info_samples=ctx.param(step, "info_samples"),
    )
    return Ranking(tuple(ranked), value.task)


step_kind(
    StepKind(
        name="rank",
        log=_logger("tacticli.viz.beliefs:log_ranking", lambda r: ((r.ranking,), {})),
        help="Rank pairs by benefit (tacticli rank).",
        options={
            "input": Option("step|path", required=True),
            "info_samples": Option("int", 0, min=0),
            "seed": Option("int", 0),
        },
        run=_run_rank,
    )
)


def _run_classify(ctx: RunContext, step: Step) -> Classification:
    from tacticli.beliefs import classify_table

    b = _beliefs_of(ctx, step, "beliefs")
    value = ctx.input(step)
    if isinstance(value, Path) and value.suffix.lower() in (".parquet", ".csv"):
        value = Table(read_table(value))
    if isinstance(value, Table):
        table = value.table
        meta = {"fingerprint": b.fingerprint, "encoder": b.encoder}
        try:
            warning = check_encoding(table, meta)
        except InputError as exc:
            raise RecipeError(f"{step.mark}: {step.id}: {exc}") from None
        if warning:
            print(f"{step.mark}: {step.id}: {warning}", file=sys.stderr)
    else:  # new trials: encode them as the training table was
        trials = _trials_of(ctx, step)
        if not b.encoder:
            raise RecipeError(
                f"{step.mark}: {step.id}.beliefs: these beliefs carry no encoder (fitted on a "
                "table without one), so trials cannot be encoded; give an encode step as input"
            )
        from tacticli.encode import encoder_from_dict

        table = encoder_from_dict(b.encoder).transform(trials)
    result = classify_table(b.beliefs, table, b.task, per_object=ctx.param(step, "per_object"))
    path = _out(ctx, step)
    if path is not None:
        _write_json(path, {"task": b.task, **result})
    return Classification(result, b.task, _name(step))


step_kind(
    StepKind(
        name="classify",
        log=_logger("tacticli.viz.beliefs:log_classification", lambda r: ((r.result, r.task), {})),
        help="Posterior class of new trials or table rows under fitted beliefs "
        "(tacticli classify).",
        options={
            "beliefs": Option("step|path", required=True, help="a fit step or beliefs file"),
            "input": Option("step|path", required=True, help="trials or a features table"),
            "per_object": Option("bool", False),
            **_COMMON,
        },
        run=_run_classify,
    )
)
