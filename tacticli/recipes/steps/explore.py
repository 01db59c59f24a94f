"""The ``explore`` step (a live identification against an emulated rig) and ``view`` (where
the recipe's recording is)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from tacticli.errors import RecipeError
from tacticli.recipes.spec import (
    Option,
    RunContext,
    Step,
    StepKind,
    inside,
    step_kind,
)
from tacticli.recipes.steps.beliefs import _beliefs_of
from tacticli.recipes.steps.results import Exploration, Trials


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
