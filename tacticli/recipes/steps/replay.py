"""The ``replay`` step: co-optimisation or identification replays over seeds
(``tacticli replay coopt|identify``)."""

from __future__ import annotations

from typing import Any

from tacticli.choices import COVARIANCES, DEFAULT_COVARIANCE
from tacticli.errors import RecipeError
from tacticli.recipes.spec import (
    Option,
    RunContext,
    Step,
    StepKind,
    step_kind,
)
from tacticli.recipes.steps.common import _COMMON, _name, _out, _table_of, _tasks, _write_json
from tacticli.recipes.steps.results import Replays


def _log_replay(ctx: RunContext, step: Step, result: Replays) -> None:
    import tacticli.viz.replay as vr

    if result.protocol == "coopt":
        vr.log_coopt_results(ctx.sink, list(result.results))
    else:
        for r in result.results:
            vr.log_identify(ctx.sink, r)


def _run_replay(ctx: RunContext, step: Step) -> Replays:

    from tacticli.parallel import runner
    from tacticli.replay import replay_coopt, replay_identify

    table = _table_of(ctx, step)
    protocol = ctx.param(step, "protocol")
    policies = ctx.param(step, "policy")
    seeds = ctx.param(step, "seeds")
    jobs = ctx.param(step, "jobs")
    results: list[Any] = []
    if protocol == "coopt":
        for task in _tasks(ctx, step, table):
            with ctx.progress(len(policies) * seeds, f"coopt {task}") as bar:
                # a task is a seed: its runs of every policy
                run = runner(jobs, on_result=lambda r, b=bar: b.update(len(r)))
                results.append(
                    replay_coopt(
                        table,
                        task,
                        policies=policies,
                        n_seeds=seeds,
                        seed=ctx.param(step, "seed"),
                        iterations=ctx.param(step, "iterations"),
                        max_combinations=ctx.param(step, "max_combinations"),
                        covariance=ctx.param(step, "covariance"),
                        density=ctx.param(step, "density"),
                        runner=run,
                    )
                )
    else:
        kw = {
            k: ctx.param(step, k)
            for k in (
                "threshold",
                "n_train",
                "budget",
                "correct_presentations",
                "test_presentations",
                "half_life",
            )
            if ctx.param(step, k) is not None
        }
        folds = ctx.param(step, "folds")
        with ctx.progress(len(policies) * seeds * (folds or 1), "identify") as bar:
            run = runner(jobs, on_result=lambda _r: bar.update(1))
            results.append(
                _identify_folds(ctx, step, table, folds, policies, seeds, run, kw)
                if folds is not None
                else replay_identify(
                    table,
                    policies=policies,
                    n_seeds=seeds,
                    train_session=_session(ctx, step, "train_session"),
                    correct_session=_opt_str(ctx.param(step, "correct_session")),
                    test_session=_session(ctx, step, "test_session"),
                    task=ctx.param(step, "task"),
                    seed=ctx.param(step, "seed"),
                    covariance=ctx.param(step, "covariance"),
                    density=ctx.param(step, "density"),
                    runner=run,
                    **kw,
                )
            )
    path = _out(ctx, step)
    if path is not None:
        _write_json(path, [r.as_dict(runs=False) for r in results])
    return Replays(protocol, tuple(results), _name(step))


def _opt_str(v: Any) -> str | None:
    return None if v is None else str(v)


def _session(ctx: RunContext, step: Step, key: str) -> str:
    v = ctx.param(step, key)
    if v is None:
        raise RecipeError(
            f"{step.mark}: {step.id}.{key}: give train_session and test_session, or folds for "
            "k-fold over trials"
        )
    return str(v)


def _identify_folds(
    ctx: RunContext, step: Step, table: Any, folds: int, policies: Any, seeds: int, run: Any,
    kw: dict[str, Any],
) -> Any:  # fmt: skip
    """``replay`` with ``protocol: identify`` and ``folds``: k-fold over trials (one session)."""
    from tacticli.replay import replay_identify_folds

    for key in ("train_session", "test_session", "correct_session"):
        if ctx.param(step, key) is not None:
            raise RecipeError(f"{step.mark}: {step.id}.{key}: folds pools the sessions: drop it")
    kw = {k: v for k, v in kw.items() if k not in ("correct_presentations", "half_life")}
    return replay_identify_folds(
        table,
        policies=policies,
        n_seeds=seeds,
        folds=folds,
        task=ctx.param(step, "task"),
        seed=ctx.param(step, "seed"),
        covariance=ctx.param(step, "covariance"),
        density=ctx.param(step, "density"),
        runner=run,
        **kw,
    )


_POLICIES = ("bayes", "systematic", "random", "infogain", "fixed", "per_second")
step_kind(
    StepKind(
        name="replay",
        log=_log_replay,
        help="Offline exploration replays (tacticli replay coopt|identify).",
        options={
            "protocol": Option("str", required=True, choices=("coopt", "identify")),
            "input": Option("step|path", required=True),
            "policy": Option("list[str]", ["bayes", "random"], choices=_POLICIES),
            "seeds": Option("int", 10, min=1),
            "seed": Option("int", 0, min=0),
            "covariance": Option("str", DEFAULT_COVARIANCE, choices=COVARIANCES),
            "density": Option("str", "gaussian", choices=("gaussian", "student")),
            "jobs": Option("int", 1, min=1),
            **_COMMON,
        },
        variants={
            "protocol": {
                "coopt": {
                    "task": Option("list[str]", required=True),
                    "iterations": Option("int", None, min=1),
                    "max_combinations": Option("int", None, min=1),
                },
                "identify": {
                    "threshold": Option("float", 0.98, min=0, max=1),
                    "train_session": Option("str", None),
                    "correct_session": Option("str", None),
                    "test_session": Option("str", None),
                    "folds": Option("int", None, min=2, help="k-fold over trials (one session)"),
                    "task": Option("str", None, help="a task's classes instead of the objects"),
                    "n_train": Option("int", None, min=1),
                    "budget": Option("int", None, min=1),
                    "correct_presentations": Option("int", None, min=0),
                    "test_presentations": Option("int", None, min=1),
                    "half_life": Option("float", None, min=0),
                },
            }
        },
        run=_run_replay,
    )
)
