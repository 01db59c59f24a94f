"""The ``evaluate`` step: best-pair accuracy, or k-fold over trials (``tacticli evaluate``)."""

from __future__ import annotations

import numpy as np

from tacticli.choices import COVARIANCES, DEFAULT_COVARIANCE
from tacticli.recipes.spec import (
    Option,
    RunContext,
    Step,
    StepKind,
    step_kind,
)
from tacticli.recipes.steps.common import _logger, _table_of, _tasks
from tacticli.recipes.steps.results import Evaluations


def _run_evaluate(ctx: RunContext, step: Step) -> Evaluations:
    from tacticli.evaluate import best_pair_accuracy, kfold_accuracy, n_combinations

    table = _table_of(ctx, step)
    evals = []
    common = {"covariance": ctx.param(step, "covariance"), "density": ctx.param(step, "density")}
    for task in _tasks(ctx, step, table):
        # as `tacticli evaluate`: the object task (and `folds`) by stratified k-fold over trials
        k = ctx.param(step, "folds") or (5 if task == "object" else None)
        if k is not None:
            with ctx.progress(k, f"evaluate {task}") as bar:
                evals.append(
                    kfold_accuracy(
                        table,
                        task,
                        folds=k,
                        seed=ctx.param(step, "seed"),
                        threshold=ctx.param(step, "threshold"),
                        progress=bar.update,
                        **common,
                    )
                )
            continue
        most = ctx.param(step, "max_combinations")
        with ctx.progress(n_combinations(table, task, most), f"evaluate {task}") as bar:
            evals.append(
                best_pair_accuracy(
                    table,
                    task,
                    max_combinations=most,
                    rng=np.random.default_rng(ctx.param(step, "seed")),
                    progress=bar.update,
                    **common,
                )
            )
    return Evaluations(tuple(evals))


step_kind(
    StepKind(
        name="evaluate",
        log=_logger("tacticli.viz.beliefs:log_evaluations", lambda r: ((r.evaluations,), {})),
        help="Best-pair accuracy: Scimeca's Table I protocol, or k-fold over trials for the "
        "object task and with folds (tacticli evaluate).",
        options={
            "input": Option("step|path", required=True),
            "task": Option("list[str]", required=True),
            "covariance": Option("str", DEFAULT_COVARIANCE, choices=COVARIANCES),
            "density": Option("str", "gaussian", choices=("gaussian", "student")),
            "folds": Option("int", None, min=2),
            "max_combinations": Option("int", None, min=1),
            "seed": Option("int", 0, min=0),
            "threshold": Option("float", 0.98, min=0, max=1),
        },
        run=_run_evaluate,
    )
)
