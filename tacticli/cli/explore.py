"""``tacticli explore``: exploration with the rig in the loop; ``replay session``: its audit."""

from __future__ import annotations

import datetime
import sys
from collections.abc import Callable
from typing import Any

import click

from tacticli.cli._common import (
    MAX_INFO_SAMPLES,
    FiniteFloatRange,
    baud_option,
    echo_json,
    echo_table,
    json_option,
)
from tacticli.cli.viz import VizTarget, viz_options
from tacticli.errors import InputError

# options explore identify and explore coopt share (each where its command lists it)
_output_option = click.option(
    "-o", "--output", required=True, type=click.Path(dir_okay=False), help="Session MCAP to write."
)
_timeout_option = click.option(
    "--timeout",
    type=FiniteFloatRange(min=0, min_open=True),
    default=10.0,
    show_default=True,
    help="Seconds past a movement's duration before it is aborted.",
)
_session_option = click.option("--session", help="Session label (default: today's date).")
_seed_option = click.option(
    "--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Policy seed root."
)


def _trigger_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """``--trigger`` and ``--duration``, as explore identify and explore coopt share them."""
    f = click.option(
        "--duration",
        type=click.FloatRange(min=0, min_open=True),
        default=2.0,
        show_default=True,
        help="Trial length in s for --trigger contact|duration.",
    )(f)
    return click.option(
        "--trigger",
        type=click.Choice(["event", "contact", "duration"]),
        default="event",
        show_default=True,
        help="How trials are cut (without the command channel the rig may send no events).",
    )(f)


@click.group("explore")
def explore() -> None:
    """Explore live with the rig in the loop (DESIGN §6): every decision is recorded."""


@explore.command("identify")
@click.argument("port")
@click.option(
    "--beliefs",
    "beliefs_path",
    required=True,
    type=click.Path(exists=True, dir_okay=False),
    help="Beliefs file from `tacticli fit` (it carries the encoder).",
)
@_output_option
@click.option(
    "--sensor", type=click.Choice(["biotac", "biotac-sp", "cyskin"]), required=True, help="Sensor."
)
@_session_option
@click.option(
    "--policy",
    type=click.Choice(["bayes", "random", "fixed", "infogain", "per_second"]),
    default="bayes",
    show_default=True,
    help="Which movement next (as in `replay identify`).",
)
@click.option(
    "--threshold",
    type=FiniteFloatRange(0, 1, min_open=True),
    default=0.98,
    show_default=True,
    help="Claim when the max posterior reaches it.",
)
@click.option(
    "--budget",
    type=click.IntRange(min=1),
    default=10,
    show_default=True,
    help="Most movements per identification.",
)
@click.option(
    "--presentations",
    type=click.IntRange(min=1),
    help="Stop after this many presentations (default: until the rig refuses or Ctrl-C).",
)
@_seed_option
@click.option(
    "--run",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Take the policy stream of this run of `replay identify --seed`.",
)
@click.option(
    "--phase",
    type=click.Choice(["test", "correct"]),
    default="test",
    show_default=True,
    help="Policy stream of the validation (test) or the correction phase.",
)
@click.option(
    "--info-samples",
    type=click.IntRange(1, MAX_INFO_SAMPLES),
    default=64,
    show_default=True,
    help="Monte Carlo draws per class for infogain.",
)
@_timeout_option
@click.option(
    "--robot-cmd",
    help="Make each movement by running this command ({movement}, {kind}, {morphology}, "
    "{presentation}, {params}, each parameter by name); no shell unless --robot-shell.",
)
@click.option("--robot-shell", is_flag=True, help="Run --robot-cmd through /bin/sh.")
@click.option(
    "--operator",
    is_flag=True,
    help="Ask the operator to make each movement (Enter when done, r redo, q stop).",
)
@_trigger_options
@click.option(
    "--supervised",
    is_flag=True,
    help="After each claim ask the operator for the truth; the trials join the memory (the "
    "beliefs file, rewritten atomically, with an append-only journal beside it).",
)
@click.option(
    "--learn",
    type=click.Choice(["all", "wrong"]),
    default="all",
    show_default=True,
    help="With --supervised: learn from every presentation, or only from wrong claims.",
)
@click.option(
    "--half-life",
    type=click.FloatRange(min=0, min_open=True),
    help="With --supervised: forget — the memory's weights times 0.5**(1/half-life) at the start.",
)
@baud_option
@viz_options
@json_option
def identify(
    port: str,
    beliefs_path: str,
    output: str,
    sensor: str,
    session: str | None,
    policy: str,
    threshold: float,
    budget: int,
    presentations: int | None,
    seed: int,
    run: int,
    phase: str,
    info_samples: int,
    timeout: float,
    robot_cmd: str | None,
    robot_shell: bool,
    operator: bool,
    trigger: str,
    duration: float,
    supervised: bool,
    learn: str,
    half_life: float | None,
    baud: int,
    as_json: bool,
    viz: VizTarget,
) -> None:
    """Identify objects live (Xu 2013 online): the rig's TSF command channel, a robot command
    or the operator makes each movement the policy picks.

    \b
    tacticli emulate --from day3.mcap --commands --port pty --object copper   # prints the pty
    tacticli explore identify /dev/pts/5 --sensor biotac --beliefs memory.beliefs.npz \\
        -o day3-live.mcap --threshold 0.98 --budget 8 --policy bayes
    tacticli explore identify /dev/ttyUSB0 --sensor biotac --beliefs memory.beliefs.npz \\
        -o day3.mcap --robot-cmd 'ros2 run touch go --movement {movement} --force {force_n}'
    tacticli explore identify /dev/pts/5 --sensor biotac --beliefs memory.beliefs.npz \\
        -o day3-live.mcap --spawn --rrd day3-live.rrd     # the live view, and a copy of it
    """
    from tacticli.live.identify import (
        LiveOptions,
        Operator,
        RobotCommand,
        Supervisor,
        explore_identify,
    )
    from tacticli.rig.serial import Trigger

    def err(text: str) -> None:
        click.echo(text, err=True, nl=False)

    if robot_cmd and operator:
        raise InputError("give --robot-cmd or --operator, not both", field="--operator")
    mover: Any = None
    if robot_cmd:
        mover = RobotCommand(robot_cmd, shell=robot_shell, timeout_s=timeout)
    elif operator:
        mover = Operator(sys.stdin, err)

    opt = LiveOptions(
        policy=policy,
        threshold=threshold,
        budget=budget,
        seed=seed,
        run=run,
        phase=phase,
        n_info_samples=info_samples,
        presentations=presentations,
        timeout_s=timeout,
        learn=learn,
        half_life=half_life,
    )
    if (half_life is not None or learn != "all") and not supervised:
        raise InputError("--learn and --half-life need --supervised", field="--supervised")

    def show(row: dict[str, Any]) -> None:
        if not as_json:
            click.echo(
                f"presentation {row['presentation']}: {row['claim']} "
                f"(p={row['max_posterior']:.4f}) after {' '.join(row['movements'])}",
                err=True,
            )

    with viz.live("explore identify") as observer:
        result = explore_identify(
            port,
            output,
            beliefs_path,
            sensor=sensor,
            session=session or datetime.date.today().isoformat(),
            options=opt,
            baud=baud,
            on_presentation=show,
            mover=mover,
            trigger=Trigger(trigger, duration_s=duration),
            supervisor=Supervisor(sys.stdin, err) if supervised else None,
            observer=observer,
        )
    d = result.summary()
    if as_json:
        echo_json({**d, "rows": result.presentations})
    else:
        echo_table([{"field": k, "value": v} for k, v in d.items()])
    if result.stopped == "interrupted":
        sys.exit(130)
    if result.stopped not in ("done", "refused", "quit"):
        sys.exit(1)


@explore.command("coopt")
@click.argument("port")
@click.option(
    "--beliefs",
    "beliefs_path",
    required=True,
    type=click.Path(exists=True, dir_okay=False),
    help="Beliefs file from `tacticli fit` (it carries the encoder; its task is the default).",
)
@_output_option
@click.option("--sensor", type=click.Choice(["biotac", "cyskin"]), required=True, help="Sensor.")
@click.option(
    "--objects",
    "objects_spec",
    required=True,
    help="The objects to present: a set name (scimeca2020, xu2013) or a YAML file as "
    "`acquire sim --objects` takes (name and labels of each).",
)
@click.option("--task", help="Task whose classes to separate (default: the beliefs' task).")
@click.option(
    "--grid",
    "grid_path",
    type=click.Path(exists=True, dir_okay=False),
    help="YAML naming the pairs to explore: `pairs: [a0@0mm, ...]`, or `movements:` and/or "
    "`morphologies:` lists (default: every pair of the encoder).",
)
@click.option(
    "--iterations",
    type=click.IntRange(min=1),
    default=40,
    show_default=True,
    help="Iterations after the initial belief (each: one trial per object).",
)
@click.option(
    "--policy",
    type=click.Choice(["bayes", "systematic", "random", "infogain"]),
    default="bayes",
    show_default=True,
    help="Which pair next (as in `replay coopt`).",
)
@_seed_option
@click.option(
    "--run",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Take the policy stream of this run of `replay coopt --seed`.",
)
@click.option(
    "--per-second",
    is_flag=True,
    help="bayes: pick the max biased benefit per second of robot time (a morphology change "
    "costs --change-s).",
)
@click.option(
    "--change-s",
    type=FiniteFloatRange(min=0),
    default=60.0,
    show_default=True,
    help="Seconds a morphology change costs, for --per-second.",
)
@click.option(
    "--mount",
    type=click.Choice(["operator", "rig"]),
    default="operator",
    show_default=True,
    help="Who changes the morphology: the operator (asked on stdin, only when it changes) or "
    "the rig (the perform command names it; PROTOCOL.md has no mount command).",
)
@click.option(
    "--robot-cmd",
    help="Make each movement by running this command ({object}, {movement}, {morphology}, "
    "{params}, each parameter by name); no shell.",
)
@click.option(
    "--operator",
    is_flag=True,
    help="Ask the operator to make each movement on the named object (Enter, r redo, q stop).",
)
@_trigger_options
@_session_option
@click.option(
    "--resume",
    type=click.Path(exists=True, dir_okay=False),
    help="Carry on a session that stopped (run `tacticli recover` on a killed one first): its "
    "trials and decisions are re-run, copied into -o, and the iterations continue.",
)
@_timeout_option
@baud_option
@viz_options
@json_option
def coopt(
    port: str,
    beliefs_path: str,
    output: str,
    sensor: str,
    objects_spec: str,
    task: str | None,
    grid_path: str | None,
    iterations: int,
    policy: str,
    seed: int,
    run: int,
    per_second: bool,
    change_s: float,
    mount: str,
    robot_cmd: str | None,
    operator: bool,
    trigger: str,
    duration: float,
    session: str | None,
    resume: str | None,
    timeout: float,
    baud: int,
    as_json: bool,
    viz: VizTarget,
) -> None:
    """Co-optimise morphology and action live (Scimeca 2020 online): each iteration the
    policy picks a pair, the operator mounts its morphology if it changed, and every object
    is touched once under it; prints the best pair and its held-out accuracy estimate.

    \b
    tacticli emulate --from scimeca-exp1.mcap --commands --coopt --port pty --taxel-offset 1000
    tacticli explore coopt /dev/pts/5 --sensor cyskin --objects scimeca2020 --task texture \\
        --beliefs texture.beliefs.npz -o coopt-live.mcap --iterations 40 --mount rig
    tacticli explore coopt /dev/ttyACM0 --sensor cyskin --objects objects.yaml --task texture \\
        --grid grid.yaml -o coopt-live.mcap --iterations 40 --beliefs texture.beliefs.npz --spawn
    """
    from tacticli.live.coopt import CooptOptions, OperatorMount, RigMount, explore_coopt
    from tacticli.live.rig import Operator, RobotCommand
    from tacticli.rig.serial import Trigger
    from tacticli.sim.objects import resolve_objects
    from tacticli.yamlfile import load_yaml

    def err(text: str) -> None:
        click.echo(text, err=True, nl=False)

    if robot_cmd and operator:
        raise InputError("give --robot-cmd or --operator, not both", field="--operator")
    if per_second and policy != "bayes":
        raise InputError("--per-second weighs the bayes policy only", field="--per-second")
    stdin = sys.stdin
    mover: Any = None
    if robot_cmd:
        mover = RobotCommand(robot_cmd, timeout_s=timeout)
    elif operator:
        mover = Operator(stdin, err)
    objects = [(o.name, dict(o.labels)) for o in resolve_objects(objects_spec, sensor)]
    grid = load_yaml(grid_path) if grid_path else None

    def show(row: dict[str, Any]) -> None:
        if not as_json:
            click.echo(
                f"iteration {row['iteration']}: {row['pair']} accuracy {row['accuracy']:.4f} "
                f"(best now {row['best_pair']} {row['best_accuracy']:.4f})",
                err=True,
            )

    with viz.live("explore coopt") as observer:
        result = explore_coopt(
            port,
            output,
            beliefs_path,
            sensor=sensor,
            session=session or datetime.date.today().isoformat(),
            objects=objects,
            task=task,
            grid=grid,
            grid_path=grid_path or "grid",
            options=CooptOptions(policy=policy, iterations=iterations, seed=seed, run=run,
                                 per_second=per_second, change_s=change_s, timeout_s=timeout),
            baud=baud,
            on_iteration=show,
            mover=mover,
            mounter=OperatorMount(stdin, err) if mount == "operator" else RigMount(),
            resume=resume,
            observer=observer,
            trigger=Trigger(trigger, duration_s=duration),
        )  # fmt: skip
    d = result.summary()
    if as_json:
        echo_json({**d, "rows": result.rows, "initial_accuracy": result.initial_accuracy,
                   "final_accuracy": result.final_accuracy})  # fmt: skip
    else:
        if result.rows:
            echo_table(result.rows)
        echo_table([{"field": k, "value": v} for k, v in d.items()])
    if result.stopped == "interrupted":
        sys.exit(130)
    if result.stopped not in ("done", "quit", "exhausted"):
        sys.exit(1)


@click.command("session")
@click.argument("session_file", type=click.Path(exists=True, dir_okay=False))
@click.option(
    "--beliefs",
    "beliefs_path",
    required=True,
    type=click.Path(exists=True, dir_okay=False),
    help="The beliefs the live session ran with.",
)
@click.option(
    "--atol",
    type=FiniteFloatRange(min=0),
    default=1e-9,
    show_default=True,
    help="Tolerance on each posterior.",
)
@json_option
def session(session_file: str, beliefs_path: str, atol: float, as_json: bool) -> None:
    """Re-run a live session's decisions offline; exit 1 if any differs (one line each).

    \b
    tacticli replay session day3-live.mcap --beliefs memory.beliefs.npz
    """
    from tacticli.live.audit import audit_session

    checked, problems = audit_session(session_file, beliefs_path, atol=atol)
    if as_json:
        echo_json({"decisions": checked, "differences": problems})
    else:
        for p in problems:
            click.echo(p)
        click.echo(f"{checked} decisions checked, {len(problems)} differ", err=True)
    if problems:
        sys.exit(1)
    if not checked:
        raise InputError("no decisions", path=session_file, field="/tacticli/decision")
