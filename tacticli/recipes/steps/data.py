"""The steps that make trials and tables: ``acquire`` (a simulated rig), ``import`` (another
lab's files) and ``encode``."""

from __future__ import annotations

from pathlib import Path

from tacticli.errors import RecipeError
from tacticli.features import write_table
from tacticli.recipes.spec import (
    Option,
    RunContext,
    Step,
    StepKind,
    step_kind,
)
from tacticli.recipes.steps.common import _COMMON, _counted, _logger, _name, _out, _trials_of
from tacticli.recipes.steps.results import Table, Trials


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
