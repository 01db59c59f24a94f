"""Real rigs over a serial port: ``acquire serial`` (for the ``acquire`` group) and ``emulate``."""

from __future__ import annotations

import contextlib
import datetime
import math
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from typing import Any

import click

from tacticli.cli._common import OutputFile, baud_option, echo_json, echo_table, json_option
from tacticli.cli.viz import VizTarget, viz_options
from tacticli.errors import InputError
from tacticli.records import Morphology, Movement


def _labels(items: tuple[str, ...]) -> dict[str, str]:
    out = {}
    for item in items:
        task, sep, cls = item.partition("=")
        if not sep or not task or not cls:
            raise InputError(f"expected TASK=CLASS, got {item!r}", field="--label")
        out[task] = cls
    return out


def _format_option(f: Callable[..., Any]) -> Callable[..., Any]:
    """``--format tsf|csv``, the wire format, as ``acquire serial`` and ``emulate`` share it."""
    return click.option(
        "--format",
        "fmt",
        type=click.Choice(["tsf", "csv"]),
        default="tsf",
        show_default=True,
        help="Wire format: TSF binary frames (PROTOCOL.md) or one CSV line per frame.",
    )(f)


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """A polite kill finishes the file like Ctrl-C does (main thread only)."""

    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


@click.command("serial")
@click.argument("port")
@baud_option
@click.option(
    "--sensor",
    type=click.Choice(["biotac", "biotac-sp", "cyskin"]),
    help="Sensor of the session (biotac-sp: a BioTac SP, 24 electrodes, frames of type 0x04).",
)
@click.option(
    "-o",
    "--output",
    required=True,
    type=OutputFile(suffixes=(".mcap",)),
    help="MCAP file to write.",
)
@click.option("--session", help="Session label (default: today's date, or the plan's).")
@click.option("--object", "obj", help="Object of every trial (without --plan).")
@click.option("--movement", help="Movement id of every trial (without --plan).")
@click.option("--morphology", default="none", show_default=True, help="Morphology id.")
@click.option("--label", "labels", multiple=True, help="TASK=CLASS label, repeatable.")
@click.option("--plan", type=click.Path(exists=True, dir_okay=False), help="Plan YAML of trials.")
@click.option(
    "--trials",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Trials (without --plan).",
)
@click.option(
    "--trigger",
    type=click.Choice(["duration", "contact", "event"]),
    default="duration",
    show_default=True,
    help="When a trial starts: at once (duration), at contact onset, or on the rig's start event.",
)
@click.option(
    "--duration",
    type=click.FloatRange(min=0, min_open=True),
    default=2.0,
    show_default=True,
    help="Trial length in s (from its start, or from contact onset).",
)
@click.option(
    "--k-sigma",
    type=float,
    default=5.0,
    show_default=True,
    help="Contact threshold in noise sigmas.",
)
@click.option(
    "--baseline-frames",
    type=click.IntRange(min=2),
    default=25,
    show_default=True,
    help="Frames after arming that give the contact baseline.",
)
@click.option(
    "--pre",
    "pre_s",
    type=click.FloatRange(min=0),
    default=0.2,
    show_default=True,
    help="Seconds kept before contact onset.",
)
@click.option(
    "--trigger-sensor", type=int, help="Finger/module whose signal triggers (default: first seen)."
)
@_format_option
@click.option(
    "--prompt/--no-prompt", default=None, help="Ask before each trial (default: with --plan)."
)
@click.option(
    "--status/--no-status",
    default=None,
    help="Live status line (default: if stderr is a terminal).",
)
@click.option("--idle-timeout", type=float, help="Stop after this many seconds without a byte.")
@click.option(
    "--disp-unit", default="mm", show_default=True, help="Unit of displacement frames (mm, rad)."
)
@viz_options
@json_option
def serial(
    port: str,
    baud: int,
    sensor: str | None,
    output: str,
    session: str | None,
    obj: str | None,
    movement: str | None,
    morphology: str,
    labels: tuple[str, ...],
    plan: str | None,
    trials: int,
    trigger: str,
    duration: float,
    k_sigma: float,
    baseline_frames: int,
    pre_s: float,
    trigger_sensor: int | None,
    fmt: str,
    prompt: bool | None,
    status: bool | None,
    idle_timeout: float | None,
    disp_unit: str,
    as_json: bool,
    viz: VizTarget,
) -> None:
    """Record labelled trials from a rig streaming TSF frames (or CSV lines) over a serial port.

    \b
    tacticli acquire serial /dev/ttyUSB0 --baud 921600 --sensor biotac -o day1.mcap \\
        --session day1 --object copper --movement static --trials 5 --trigger contact
    tacticli acquire serial /dev/ttyACM0 --sensor cyskin --plan plan.yaml -o day1.mcap \\
        --spawn                              # watch the signals arrive in Rerun
    """
    from tacticli.rig import serial as acq

    if plan:
        p = acq.load_plan(plan)
        specs = list(p.trials)
        sensor = sensor or p.sensor
        session = session or p.session
    else:
        if not obj or not movement:
            raise InputError("give --object and --movement, or a --plan", field="--object")
        spec = acq.TrialSpec(obj, Movement(movement), Morphology(morphology), _labels(labels))
        specs = [spec] * trials
    if sensor is None:
        raise InputError(
            "give --sensor biotac|biotac-sp|cyskin (or `sensor:` in the plan)", field="--sensor"
        )
    session = session or datetime.date.today().isoformat()
    use_prompt = bool(plan) if prompt is None else prompt
    err = sys.stderr
    show = err.isatty() if status is None else status
    with _sigterm_as_interrupt(), viz.live("acquire serial") as observer:
        result = acq.acquire_serial(
            port,
            output,
            specs,
            sensor=sensor,
            session=session,
            baud=baud,
            fmt=fmt,
            trigger=acq.Trigger(
                mode=trigger,
                duration_s=duration,
                k_sigma=k_sigma,
                baseline_frames=baseline_frames,
                pre_s=pre_s,
                sensor=trigger_sensor,
            ),
            prompter=acq.Prompter(sys.stdin, lambda s: click.echo(s, err=True, nl=False))
            if use_prompt
            else None,
            status=(lambda s: click.echo("\r" + s, err=True, nl=False)) if show else None,
            idle_timeout=idle_timeout,
            disp_unit=disp_unit,
            observer=observer,
        )
    if show:
        click.echo(err=True)
    d = result.as_dict()
    if as_json:
        echo_json(d)
    else:
        d.pop("trial_ids")
        d["discarded"] = ", ".join(result.discarded) or "-"
        echo_table([{"field": k, "value": v} for k, v in d.items()])
    # What was recorded is saved either way; the exit code says whether the plan was done.
    if result.stopped == "interrupted":
        sys.exit(130)
    if result.stopped not in ("done", "quit"):
        click.echo(
            f"stopped ({result.stopped}) after {len(result.trials)} of {len(specs)} trials",
            err=True,
        )
        sys.exit(1)


@click.command()
@click.argument("sensor", required=False, type=click.Choice(["biotac", "cyskin"]))
@click.option(
    "--from", "source", type=click.Path(exists=True), help="Replay a recorded MCAP file or folder."
)
@click.option(
    "--port",
    default="pty",
    show_default=True,
    help="`pty` (prints its path), a device or a pyserial URL.",
)
@baud_option
@click.option(
    "--speed", default="1", show_default=True, help="Times the real rate, or `max` (unpaced)."
)
@click.option(
    "--trials", type=click.IntRange(min=1), default=5, show_default=True, help="Simulated trials."
)
@click.option(
    "--model",
    type=click.Choice(["biotac", "sp"]),
    default="biotac",
    show_default=True,
    help="Simulated BioTac model; sp: a BioTac SP (24 electrodes, sent as type-0x04 frames).",
)
@click.option("--object", "obj", help="Simulated object (or filter of --from).")
@click.option("--movement", help="Simulated movement (or filter of --from).")
@click.option("--morphology", help="Simulated morphology (or filter of --from).")
@click.option(
    "--seed", type=int, default=0, show_default=True, help="Seed of the simulation and the faults."
)
@_format_option
@click.option("--raw-spi", is_flag=True, help="Send BioTac frames as raw SPI words (type 0x02).")
@click.option(
    "--events/--no-events", default=True, show_default=True, help="Trial start/end event frames."
)
@click.option(
    "--idle",
    "idle_s",
    type=click.FloatRange(min=0),
    default=1.0,
    show_default=True,
    help="Seconds of rest frames before each trial.",
)
@click.option(
    "--gap",
    "gap_s",
    type=click.FloatRange(min=0),
    default=0.2,
    show_default=True,
    help="Seconds of silence after each trial.",
)
@click.option(
    "--junk-rate",
    type=click.FloatRange(0, 1),
    default=0.0,
    help="Junk bytes before a frame, per frame.",
)
@click.option(
    "--flip-rate", type=click.FloatRange(0, 1), default=0.0, help="One flipped bit, per frame."
)
@click.option(
    "--drop-rate", type=click.FloatRange(0, 1), default=0.0, help="Dropped frames, per frame."
)
@click.option(
    "--junk-max",
    type=click.IntRange(min=1),
    default=32,
    show_default=True,
    help="Most junk bytes inserted at once (with --junk-rate).",
)
@click.option("--fault-events", is_flag=True, help="Let faults hit event frames too.")
@click.option(
    "--seq-start",
    type=click.IntRange(0, 65535),
    default=0,
    show_default=True,
    help="First frame sequence number (it wraps at 65535).",
)
@click.option(
    "--device-start-us",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Device clock at the first frame, in µs.",
)
@click.option(
    "--wait/--no-wait",
    default=True,
    show_default=True,
    help="pty: wait for a reader before streaming.",
)
@click.option(
    "--linger",
    type=float,
    default=5.0,
    show_default=True,
    help="pty: seconds to wait for the reader to close after the last frame.",
)
@click.option(
    "--commands/--no-commands",
    default=None,
    help="Answer the command channel (PROTOCOL.md 0x30/0x31): each 'perform movement' streams "
    "an unused recorded trial of the presented object under it; --no-commands: never reply, "
    "read `PAIR [PRESENTATION]` lines on stdin instead (a rig without a bridge). Default: "
    "stream the whole session.",
)
@click.option(
    "--per-object",
    type=click.IntRange(min=1),
    help="With --commands: present each object this many times, in the order and with the "
    "draws of `replay identify --seed SEED` (run --run, phase --phase).",
)
@click.option(
    "--coopt",
    is_flag=True,
    help="With --commands: draw what `replay coopt --seed SEED` run --run draws (each object's "
    "trials of a pair in the replay's order, none reused; the command names the object).",
)
@click.option(
    "--run", type=click.IntRange(min=0), default=0, show_default=True, help="Replay run index."
)
@click.option(
    "--phase",
    type=click.Choice(["test", "correct"]),
    default="test",
    show_default=True,
    help="Replay phase whose draws to make.",
)
@click.option("--session", "session_", help="Only trials of this session (with --commands).")
@click.option(
    "--taxel-offset",
    type=click.IntRange(0, 65535),
    default=0,
    show_default=True,
    help="With --commands: add this to every CySkin count (the wire's u16 cannot carry the "
    "negative counts of some recordings; frame differences, and PCA, do not change).",
)
@click.option(
    "--serve/--once",
    default=False,
    show_default=True,
    help="With --commands: keep serving when the host closes the port (a restarted session "
    "reconnects), or stop.",
)
@json_option
def emulate(
    sensor: str | None,
    source: str | None,
    port: str,
    baud: int,
    speed: str,
    trials: int,
    model: str,
    obj: str | None,
    movement: str | None,
    morphology: str | None,
    seed: int,
    fmt: str,
    raw_spi: bool,
    events: bool,
    idle_s: float,
    gap_s: float,
    junk_rate: float,
    flip_rate: float,
    drop_rate: float,
    junk_max: int,
    fault_events: bool,
    seq_start: int,
    device_start_us: int,
    wait: bool,
    linger: float,
    commands: bool | None,
    per_object: int | None,
    coopt: bool,
    run: int,
    phase: str,
    session_: str | None,
    taxel_offset: int,
    serve: bool,
    as_json: bool,
) -> None:
    """Stream a simulated or recorded session as TSF frames into a pty or serial port.

    \b
    tacticli emulate biotac --port pty --object copper --movement static
    tacticli emulate biotac --model sp --port pty --trials 2
    tacticli emulate --from day1.mcap --port pty --speed 20 --junk-rate 0.01 --flip-rate 0.01
    tacticli emulate --from day3.mcap --commands --port pty --object copper
    tacticli emulate --from xu.mcap --commands --session day3 --per-object 10 --seed 0
    """
    from tacticli.rig import emulate as em

    if commands is not None:
        _bridge(source, sensor, trials, obj, seed, commands, per_object, run, phase, session_,
                speed, raw_spi, idle_s, gap_s, junk_rate, flip_rate, drop_rate, junk_max, port,
                as_json, taxel_offset, serve, coopt, model)  # fmt: skip
        return

    try:
        rate = math.inf if speed.lower() in ("max", "inf") else float(speed)
    except ValueError:
        raise InputError(f"expected a number or `max`, got {speed!r}", field="--speed") from None
    if not rate > 0:
        raise InputError("expected a positive speed", field="--speed")
    if source:
        filters = {
            k: [v]
            for k, v in (("objects", obj), ("movements", movement), ("morphologies", morphology))
            if v
        }
        trial_iter = em.trials_from_file(source, **filters)
    elif sensor:
        trial_iter = em.simulated_trials(sensor, trials, obj, movement, morphology, seed, model)
    else:
        raise InputError("give a SENSOR to simulate or --from FILE.mcap", field="SENSOR")
    if fmt == "csv":
        frames = em.csv_lines(trial_iter, gap_s=gap_s, device_start_us=device_start_us)
    else:
        frames = em.session_frames(
            trial_iter,
            raw_spi=raw_spi,
            events=events,
            idle_s=idle_s,
            gap_s=gap_s,
            seq_start=seq_start,
            device_start_us=device_start_us,
        )
    faults = em.Faults(junk_rate, flip_rate, drop_rate, junk_max, seed, fault_events)
    out = em.PtyPort(drop_unread=not wait) if port == "pty" else em.SerialPort(port, baud)
    with _sigterm_as_interrupt(), out:
        click.echo(f"{'pty' if port == 'pty' else 'port'}: {out.path}")
        sys.stdout.flush()
        if isinstance(out, em.PtyPort) and wait:
            out.wait_for_reader()
        runner = em.Emulator(
            frames, out.write, speed=rate, faults=faults, line_mode=fmt == "csv", record=False
        )
        try:
            stats = runner.run()
        except KeyboardInterrupt:
            stats = runner.stats
            stats.stopped = "interrupted"
        if isinstance(out, em.PtyPort) and stats.stopped == "done":
            out.wait_closed(linger)
    d = stats.as_dict()
    if as_json:
        echo_json(d)
    else:
        echo_table([{"field": k, "value": v} for k, v in d.items()])


def _bridge(
    source: Any, sensor: Any, n: int, obj: Any, seed: int, commands: bool, per_object: Any,
    run: int, phase: str, session_: Any, speed: str, raw_spi: bool, idle_s: float,
    gap_s: float, junk_rate: float, flip_rate: float, drop_rate: float, junk_max: int,
    port: str, as_json: bool, taxel_offset: int = 0, serve: bool = False, coopt: bool = False,
    model: str = "biotac",
) -> None:  # fmt: skip
    """``emulate --commands|--no-commands``: a bridge that answers (or an operator's rig)."""
    import numpy as np

    from tacticli.rig import emulate as em

    if port != "pty":
        raise InputError("--commands needs --port pty (a bridge on a pty)", field="--port")
    try:
        rate = math.inf if speed.lower() in ("max", "inf") else float(speed)
    except ValueError:
        raise InputError(f"expected a number or `max`, got {speed!r}", field="--speed") from None
    if source:
        pool = list(em.trials_from_file(source, **({"sessions": [session_]} if session_ else {})))
    elif sensor:
        pool = list(em.simulated_trials(sensor, n, obj, None, None, seed, model))
    else:
        raise InputError("give a SENSOR to simulate or --from FILE.mcap", field="SENSOR")
    if sum((per_object is not None, obj is not None, coopt)) > 1:
        raise InputError("give one of --object, --per-object and --coopt", field="--coopt")
    if per_object is not None:
        pools = em.replay_draws(pool, seed=seed, run=run, phase=phase, per_object=per_object)
    elif coopt:
        pools = em.coopt_draws(pool, seed=seed, run=run)
    else:  # one object throughout, or (neither) the object each command names
        pools = em.Pools(pool, np.random.default_rng(seed), object=obj)
    faults = em.Faults(junk_rate, flip_rate, drop_rate, junk_max, seed)
    with _sigterm_as_interrupt(), em.PtyPort() as out:
        click.echo(f"pty: {out.path}")
        sys.stdout.flush()
        bridge = em.Bridge(out, pools, speed=rate, faults=faults, raw_spi=raw_spi, idle_s=idle_s,
                           gap_s=gap_s, commands=commands, taxel_offset=taxel_offset,
                           lines=None if commands else sys.stdin)  # fmt: skip
        try:
            while True:
                if not commands:
                    out.wait_for_reader()
                stats = bridge.run()
                if not serve or stats.stopped != "reader closed":
                    break
                out.wait_for_reader()  # a bridge outlives its host: the next session connects
        except KeyboardInterrupt:
            stats = bridge.stats
            stats.stopped = "interrupted"
    d = {**stats.as_dict(), "reused": pools.reused}
    if as_json:
        echo_json(d)
    else:
        echo_table([{"field": k, "value": v} for k, v in d.items()])
