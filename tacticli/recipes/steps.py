"""Recipe step kinds, named after CLI commands and calling the same library functions.

Each step returns an in-memory result (trials, a features table, beliefs, a ranking, an
evaluation, replay results) that later steps take by step id, and writes the files it is asked
to write (``output:``) into the recipe's output folder.
"""

from __future__ import annotations

import importlib
import json
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from tacticli.choices import COVARIANCES, DEFAULT_COVARIANCE
from tacticli.errors import InputError, RecipeError
from tacticli.features import FeatureTable, check_encoding, read_table, write_table
from tacticli.fileio import write_atomic
from tacticli.recipes.spec import (
    STEP_KINDS,
    Option,
    RunContext,
    Step,
    StepKind,
    inside,
    step_kind,
)
from tacticli.records import Trial

# ------------------------------------------------------------------------------ result types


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


# ---------------------------------------------------------------------------------- helpers


def _trials_of(ctx: RunContext, step: Step) -> list[Trial]:
    value = ctx.input(step)
    if isinstance(value, Trials):
        return list(value.trials)
    if isinstance(value, Path):
        from tacticli.store.cache import read_cached

        return read_cached(value)
    raise RecipeError(
        f"{step.mark}: {step.id}.input: expected trials (an acquire/import step "
        f"or an MCAP file), got a {type(value).__name__} step"
    )


def _table_of(ctx: RunContext, step: Step) -> FeatureTable:
    value = ctx.input(step)
    if isinstance(value, Table):
        return value.table
    if isinstance(value, Path):
        return read_table(value)
    raise RecipeError(
        f"{step.mark}: {step.id}.input: expected a features table (an encode "
        f"step or a .parquet/.csv file), got a {type(value).__name__} step"
    )


def _name(step: Step) -> str | None:
    """The step's output file as the recipe names it (relative to the output folder)."""
    name = step.params.get("output")
    return str(name) if name else None


def _write_json(path: Path, doc: Any) -> None:
    text = json.dumps(doc, indent=1)
    write_atomic(path, lambda fh: fh.write(text), binary=False)


def _out(ctx: RunContext, step: Step) -> Path | None:
    name = step.params.get("output")
    return ctx.out(str(name)) if name else None


def _counted(items: Iterable[Any], bar: Any) -> Iterator[Any]:
    for item in items:
        yield item
        bar.update(1)


def _tasks(ctx: RunContext, step: Step, table: FeatureTable) -> list[str]:
    task = ctx.param(step, "task")
    tasks = task if isinstance(task, list) else [task]
    bad = [t for t in tasks if t not in table.tasks and t != "object"]
    if bad:
        raise RecipeError(
            f"{step.mark}: {step.id}.task: no label column {bad[0]!r}; the table has "
            f"{', '.join(table.tasks) or 'none'}"
        )
    return tasks


def _logger(target: str, arg: Callable[[Any], tuple[tuple[Any, ...], dict[str, Any]]]):
    """A step's ``log``: import ``module:function`` of tacticli.viz only when a recording is
    open, and call it with the sink and what ``arg(result)`` picks from the step's result."""

    def log(ctx: RunContext, step: Step, result: Any) -> None:
        module, _, attr = target.partition(":")
        fn = getattr(importlib.import_module(module), attr)
        args, kwargs = arg(result)
        fn(ctx.sink, *args, **kwargs)

    return log


# ------------------------------------------------------------------------------------ steps


def _log_fit(ctx: RunContext, step: Step, result: Beliefs) -> None:
    from tacticli.viz.beliefs import log_beliefs

    log_beliefs(ctx.sink, result.beliefs)


def _log_replay(ctx: RunContext, step: Step, result: Replays) -> None:
    import tacticli.viz.replay as vr

    if result.protocol == "coopt":
        vr.log_coopt_results(ctx.sink, list(result.results))
    else:
        for r in result.results:
            vr.log_identify(ctx.sink, r)


_COMMON = {"output": Option("path", help="file to write in the output folder", writes=True)}


def _run_acquire(ctx: RunContext, step: Step) -> Trials:
    from tacticli.sim import resolve_objects, simulate_biotac, simulate_cyskin, xu_movements

    rig = ctx.param(step, "rig")
    seed = ctx.param(step, "seed")
    objects = resolve_objects(ctx.param(step, "objects"), rig)
    if rig == "cyskin":
        from tacticli.sim import sinusoid_grid

        grid = {k: ctx.param(step, k) for k in ("Ax", "Ay", "Az", "wx", "wy", "wz")}
        morph = ctx.param(step, "morphologies")
        movements = sinusoid_grid(**grid)
        total = len(objects) * len(movements) * len(morph) * ctx.param(step, "repeats")
        trials = simulate_cyskin(
            objects,
            movements,
            morph,
            repeats=ctx.param(step, "repeats"),
            seed=seed,
            session=ctx.param(step, "session"),
        )
    else:
        movements = xu_movements(ctx.param(step, "movements"))
        total = len(objects) * len(movements) * ctx.param(step, "trials")
        total *= ctx.param(step, "sessions")
        trials = simulate_biotac(
            objects,
            movements,
            trials=ctx.param(step, "trials"),
            sessions=ctx.param(step, "sessions"),
            seed=seed,
        )
    with ctx.progress(total, f"simulating {rig}") as bar:
        got = tuple(_counted(trials, bar))
    path = _out(ctx, step)
    if path is not None:
        from tacticli.store import write_session

        write_session(path, got, metadata={"sensor": rig, "source": f"sim {rig}", "seed": seed})
    return Trials(got, _name(step))


step_kind(
    StepKind(
        name="acquire",
        log=_logger("tacticli.viz.raw:log_trials", lambda r: ((r.trials,), {})),
        help="Simulated rigs (tacticli acquire sim).",
        options={
            "rig": Option("str", required=True, choices=("cyskin", "biotac")),
            "seed": Option("int", 0, min=0),
            "objects": Option("str", None),
            **_COMMON,
        },
        variants={
            "rig": {
                "cyskin": {
                    "objects": Option("str", "scimeca2020"),
                    "repeats": Option("int", 10, min=1),
                    "morphologies": Option("list[str]", ["0mm", "3mm", "5mm"]),
                    "session": Option("str", "day1"),
                    "Ax": Option("list[float]", [-2.5, 0.0, 2.5]),
                    "Ay": Option("list[float]", [-2.5, 0.0, 2.5]),
                    "Az": Option("list[float]", [1.0]),
                    "wx": Option("list[float]", [3.0]),
                    "wy": Option("list[float]", [3.0]),
                    "wz": Option("list[float]", [1.0]),
                },
                "biotac": {
                    "objects": Option("str", "xu2013"),
                    "trials": Option("int", 5, min=1),
                    "sessions": Option("int", 3, min=1),
                    "movements": Option(
                        "list[str]",
                        ["press", "slide", "static"],
                        choices=("press", "slide", "static"),
                    ),
                },
            }
        },
        run=_run_acquire,
    )
)


def _run_import(ctx: RunContext, step: Step) -> Trials:
    fmt = ctx.param(step, "format")
    src = ctx.input(step)
    if not isinstance(src, Path):
        raise RecipeError(f"{step.mark}: {step.id}.input: expected a path to import from")
    if fmt == "scimeca":
        from tacticli.importers.scimeca import read_scimeca

        trials = tuple(read_scimeca(src))
    else:
        from tacticli.importers.phac import read_phac

        trials = tuple(read_phac(src))
    path = _out(ctx, step)
    if path is not None:
        from tacticli.store import write_session

        write_session(path, trials, metadata={"source": str(src), "importer": fmt})
    return Trials(trials, _name(step))


step_kind(
    StepKind(
        name="import",
        log=_logger("tacticli.viz.raw:log_trials", lambda r: ((r.trials,), {})),
        help="Real recordings (tacticli import scimeca|phac).",
        options={
            "format": Option("str", required=True, choices=("scimeca", "phac")),
            "input": Option("step|path", required=True),
            **_COMMON,
        },
        run=_run_import,
    )
)


def _run_encode(ctx: RunContext, step: Step) -> Table:
    from tacticli.encode import make_encoder

    method = ctx.param(step, "method")
    trials = _trials_of(ctx, step)
    p = ctx.params(step)
    enc = make_encoder(method, **{k: p[k] for k in _ENCODE_OPTIONS[method]})
    table = enc.fit_transform(trials)
    path = _out(ctx, step)
    if path is not None:
        write_table(table, path)
    return Table(table, _name(step))


_LENGTH = Option("str", "truncate", help="truncate, resample, or a frame count")
_BASELINE = Option("str", "first", choices=("first", "none"))
# the options of `tacticli encode METHOD`, with the same names and defaults
_ENCODE_OPTIONS: dict[str, dict[str, Option]] = {
    "pca": {"components": Option("int", 2, min=1), "baseline": _BASELINE, "length": _LENGTH},
    "lda": {
        "task": Option("str", required=True),
        "components": Option("int", None, min=1),
        "baseline": _BASELINE,
        "length": _LENGTH,
    },
    "standard": {"baseline": _BASELINE, "length": _LENGTH},
    "biotac": {
        "features": Option("str", None),
        "electrodes": Option(
            "str",
            "18",
            help="1-based electrode numbers such as 18 or E7,E8, or 'all'",
            pattern=r"(?i)all|E?\d+(,\s*E?\d+)*",
        ),
        "onset": Option("str", None, choices=("auto", "pdc", "start")),
        "onset_threshold": Option("float", 10.0, min=0),
        "compliance_s": Option("float", 4.0, min=0),
        "thermal_s": Option("float", 15.0, min=0),
        "avg_s": Option("float", 0.5, min=0),
        "fingers": Option("str", "mean"),
    },
}
step_kind(
    StepKind(
        name="encode",
        log=_logger("tacticli.viz.beliefs:log_encoding", lambda r: ((r.table,), {})),
        help="Encoders (tacticli encode pca|biotac|lda|standard).",
        options={
            "method": Option("str", required=True, choices=("pca", "biotac", "lda", "standard")),
            "input": Option("step|path", required=True),
            **_COMMON,
        },
        variants={"method": _ENCODE_OPTIONS},
        run=_run_encode,
    )
)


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


def _run_explore(ctx: RunContext, step: Step) -> Exploration:
    """``tacticli emulate --from REC --commands`` on a pty and ``tacticli explore identify``
    against it: the bridge runs in a thread of this process, the loop is the CLI's own."""
    import tempfile
    import threading

    from tacticli.beliefs import write_beliefs
    from tacticli.live.identify import LiveOptions, explore_identify
    from tacticli.rig import emulate as em
    from tacticli.rig import serial as acq

    p = ctx.params(step)
    b = _beliefs_of(ctx, step, "beliefs")
    rec = ctx.input(step, "emulate")
    session = p["session"]
    if isinstance(rec, Trials):
        pool = [t for t in rec.trials if session is None or t.session == session]
    elif isinstance(rec, Path):
        pool = list(em.trials_from_file(str(rec), **({"sessions": [session]} if session else {})))
    else:
        raise RecipeError(
            f"{step.mark}: {step.id}.emulate: expected a recording (an acquire or import step, "
            f"or an MCAP file), got a {type(rec).__name__} step"
        )
    if not pool:
        raise RecipeError(f"{step.mark}: {step.id}.emulate: no trials"
                          + (f" of session {session!r}" if session else ""))  # fmt: skip
    sensors = {t.sensor for t in pool}
    if len(sensors) != 1:
        raise RecipeError(f"{step.mark}: {step.id}.emulate: expected one sensor, got {sensors}")
    if p["per_object"] is not None and p["object"] is not None:
        raise RecipeError(f"{step.mark}: {step.id}: give per_object or object, not both")
    if p["per_object"] is not None:
        pools = em.replay_draws(pool, seed=p["seed"], run=p["run"], phase=p["phase"],
                                per_object=p["per_object"])  # fmt: skip
    else:
        pools = em.Pools(pool, np.random.default_rng(p["seed"]), object=p["object"])
    opt = LiveOptions(
        policy=p["policy"], threshold=p["threshold"], budget=p["budget"], seed=p["seed"],
        run=p["run"], phase=p["phase"], n_info_samples=p["info_samples"],
        presentations=p["presentations"], timeout_s=p["timeout"],
    )  # fmt: skip
    name = str(p["output"] or f"{step.id}.mcap")
    out = ctx.out(name)
    with tempfile.TemporaryDirectory(prefix="tacticli-explore-") as tmp:
        if b.path is not None and isinstance(ctx.input(step, "beliefs"), Path):
            beliefs_path = Path(b.path)
        elif b.path is not None:  # the fit step wrote it into the output folder
            beliefs_path = ctx.recipe.output / b.path
        else:  # beliefs only in memory: the loop reads a file (removed after the step)
            beliefs_path = Path(tmp) / "beliefs.npz"
            write_beliefs(beliefs_path, b.beliefs, task=b.task, durations_s=b.durations_s,
                          encoder=b.encoder, fingerprint=b.fingerprint)  # fmt: skip
        pty = em.PtyPort()
        bridge = em.Bridge(pty, pools)
        thread = threading.Thread(target=bridge.run, name="tacticli-emulate", daemon=True)
        thread.start()
        try:
            port = acq.open_port(pty.path)
            try:
                res = explore_identify(port, out, beliefs_path, sensor=sensors.pop(),
                                       session=str(p["label"] or session or step.id),
                                       options=opt)  # fmt: skip
            finally:
                port.close()
        finally:
            thread.join(20)
            pty.close()
    stats = {k: v for k, v in res.summary().items() if k not in ("path", "overhead_ms_median")}
    return Exploration(tuple(res.presentations), stats, name)


def _log_explore(ctx: RunContext, step: Step, result: Exploration) -> None:
    """The session drawn from its file, as ``explore identify --rrd`` draws it live."""
    from tacticli.viz.live import log_session

    if result.path is not None:
        log_session(ctx.sink, inside(ctx.recipe.output, result.path))


step_kind(
    StepKind(
        name="explore",
        log=_log_explore,
        help="Live identification against an emulated rig (tacticli emulate --from REC "
        "--commands, then tacticli explore identify on its pty).",
        options={
            "beliefs": Option("step|path", required=True, help="a fit step or a beliefs file"),
            "emulate": Option(
                "step|path", required=True, help="the recording the emulated rig answers from"
            ),
            "session": Option("str", None, help="only the recording's trials of this session"),
            "per_object": Option(
                "int",
                None,
                min=1,
                help="replay identify's draws (emulate "
                "--per-object): this many presentations of each object",
            ),
            "object": Option("str", None, help="one object throughout (emulate --object)"),
            "label": Option("str", None, help="session label (default: session, or the step id)"),
            "policy": Option(
                "str", "bayes", choices=("bayes", "random", "fixed", "infogain", "per_second")
            ),
            "threshold": Option("float", 0.98, min=0, max=1),
            "budget": Option("int", 10, min=1),
            "presentations": Option("int", None, min=1),
            "seed": Option("int", 0, min=0),
            "run": Option("int", 0, min=0),
            "phase": Option("str", "test", choices=("test", "correct")),
            "info_samples": Option("int", 64, min=1),
            "timeout": Option("float", 10.0, min=0.1),
            "output": Option(
                "path",
                help="session MCAP in the output folder (default: <step id>.mcap)",
                writes=True,
            ),
        },
        run=_run_explore,
    )
)


def _run_view(ctx: RunContext, step: Step) -> dict[str, Any]:
    rrd = ctx.recipe.output / ctx.recipe.rrd if ctx.recipe.rrd else None
    if ctx.param(step, "spawn") and rrd is not None:
        from tacticli.viz import spawn_viewer

        spawn_viewer()
    return {"rrd": str(rrd) if rrd else None, "open_with": f"tacticli view {rrd}" if rrd else None}


step_kind(
    StepKind(
        name="view",
        help="Say (or, with spawn: true, open) where the recipe's recording is.",
        options={"spawn": Option("bool", False)},
        run=_run_view,
        cache=False,
    )
)


def step_names() -> Sequence[str]:
    return sorted(STEP_KINDS)
