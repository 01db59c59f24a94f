"""``tacticli acquire``: record trials from a simulated rig (``sim``) or a serial port."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import click

from tacticli.cli._common import OutputFile, echo_json, echo_table, json_option, progress
from tacticli.cli.serial import serial
from tacticli.cli.viz import VizTarget, raw_viz_options
from tacticli.errors import FormatError, InputError
from tacticli.yamlfile import load_yaml

_GRID_KEYS = ("Ax", "Ay", "Az", "wx", "wy", "wz")


@click.group("acquire")
def acquire() -> None:
    """Record trials into MCAP sessions, from a simulated rig or a serial port.

    \b
    tacticli acquire sim cyskin -o cyskin-sim.mcap --repeats 10 --seed 0
    """


@acquire.group("sim")
def sim() -> None:
    """Simulated rigs that behave like the papers' (deterministic given --seed).

    \b
    tacticli acquire sim cyskin -o cyskin-sim.mcap --repeats 10 --seed 0
    tacticli acquire sim biotac -o biotac-sim.mcap --objects xu2013 --trials 5 --sessions 3
    """


def _floats(name: str, text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise InputError(f"expected comma-separated numbers, got {text!r}", field=name) from None
    if not values:
        raise InputError("expected at least one number", field=name)
    return values


def _grid_file(path: str) -> dict[str, list[float]]:
    p = Path(path)
    doc = load_yaml(p)
    if not isinstance(doc, dict) or not doc:
        raise FormatError(
            f"expected a mapping of {', '.join(_GRID_KEYS)} to lists of numbers", path=p
        )
    out: dict[str, list[float]] = {}
    for key, value in doc.items():
        if key not in _GRID_KEYS:
            raise FormatError(
                f"unknown key; expected one of {', '.join(_GRID_KEYS)}", path=p, field=str(key)
            )
        values = value if isinstance(value, list) else [value]
        try:
            out[key] = [float(v) for v in values]
        except (TypeError, ValueError):
            raise FormatError("expected numbers", path=p, field=key) from None
        if not out[key]:
            raise FormatError("expected at least one number", path=p, field=key)
    return out


def _report(rows: list[dict[str, Any]], as_json: bool) -> None:
    if as_json:
        echo_json(rows)
    else:
        echo_table(rows, ["file", "sensor", "objects", "pairs", "trials", "frames", "mib"])


def _run(sensor: str, total: int, as_json: bool, viz: VizTarget, **kwargs: Any) -> None:
    from tacticli.sim import record_simulation

    with progress(range(total), length=total, label=f"simulating {sensor}") as bar:
        rows = record_simulation(sensor, on_trial=lambda: bar.update(1), **kwargs)
    viz.log_raw("acquire", kwargs["output"])
    _report(rows, as_json)


# the seed of both simulated rigs
_seed_option = click.option(
    "--seed",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Seed of the simulation: the same seed writes the same file.",
)


def _grid_option(name: str, default: str, unit: str) -> Any:
    return click.option(
        f"--{name}",
        name,
        default=default,
        show_default=True,
        help=f"Comma-separated {unit} values of {name} (the grid is every combination).",
    )


@sim.command("cyskin")
@click.option(
    "-o", "--output", required=True, type=OutputFile(suffixes=(".mcap",)), help="MCAP file."
)
@click.option(
    "--objects", default="scimeca2020", show_default=True, help="Object set or YAML file."
)
@click.option("--repeats", type=click.IntRange(min=1), default=10, show_default=True,
              help="Touches per object and pair.")  # fmt: skip
@_seed_option
@click.option("--morphologies", default="0mm,3mm,5mm", show_default=True,
              help="0mm (flat2mm), 3mm (cone3mm), 5mm (cone5mm), or any <h>mm.")  # fmt: skip
@_grid_option("Ax", "-2.5,0,2.5", "amplitude (mm)")
@_grid_option("Ay", "-2.5,0,2.5", "amplitude (mm)")
@_grid_option("Az", "1", "amplitude (mm, into the object)")
@_grid_option("wx", "3", "angular frequency (rad/s)")
@_grid_option("wy", "3", "angular frequency (rad/s)")
@_grid_option("wz", "1", "angular frequency (rad/s)")
@click.option("--grid", type=click.Path(exists=True, dir_okay=False),
              help="YAML mapping of Ax..wz to lists; overrides the options.")  # fmt: skip
@click.option("--session", default="day1", show_default=True, help="Session label.")
@click.option(
    "--displacement", is_flag=True, help="Also record the probe path (robot/displacement)."
)
@json_option
@raw_viz_options
def sim_cyskin(
    output: str,
    objects: str,
    repeats: int,
    seed: int,
    morphologies: str,
    Ax: str,
    Ay: str,
    Az: str,
    wx: str,
    wy: str,
    wz: str,
    grid: str | None,
    session: str,
    displacement: bool,
    as_json: bool,
    viz: VizTarget,
) -> None:
    """Simulate Scimeca 2020's CySkin rig: 8 objects x 27 morphology-action pairs by default.

    \b
    tacticli acquire sim cyskin -o cyskin-sim.mcap --repeats 10 --seed 0
    tacticli acquire sim cyskin -o small.mcap --morphologies 0mm,3mm --Ax=-2.5,2.5 --Ay 0
    """
    from tacticli.sim import parse_morphology, resolve_objects, sinusoid_grid

    objs = resolve_objects(objects, "cyskin")
    axes = {"Ax": Ax, "Ay": Ay, "Az": Az, "wx": wx, "wy": wy, "wz": wz}
    values = {k: _floats(f"--{k}", v) for k, v in axes.items()}
    if grid:
        values.update(_grid_file(grid))
    movements = sinusoid_grid(**values)
    names = [m.strip() for m in morphologies.split(",") if m.strip()]
    if not names:
        raise InputError("expected at least one morphology", field="--morphologies")
    morphs = [parse_morphology(m) for m in names]
    if len({m.id for m in morphs}) != len(morphs):
        raise InputError("a morphology is given twice", field="--morphologies")
    total = len(objs) * len(movements) * len(morphs) * repeats
    _run(
        "cyskin",
        total,
        as_json,
        viz,
        output=output,
        objects=objs,
        movements=movements,
        morphologies=morphs,
        repeats=repeats,
        seed=seed,
        session=session,
        displacement=displacement,
    )


@sim.command("biotac")
@click.option("-o", "--output", required=True, type=click.Path(),
              help="MCAP file, or a folder for one file per session.")  # fmt: skip
@click.option("--objects", default="xu2013", show_default=True, help="Object set or YAML file.")
@click.option("--trials", type=click.IntRange(min=1), default=5, show_default=True,
              help="Trials per object, movement and session.")  # fmt: skip
@click.option("--sessions", type=click.IntRange(min=1), default=3, show_default=True,
              help="Days; baselines and the room drift between them.")  # fmt: skip
@click.option("--movements", default="press,slide,static", show_default=True,
              help="Subset of press, slide, static.")  # fmt: skip
@click.option("--model", type=click.Choice(["biotac", "sp"]), default="biotac", show_default=True,
              help="sp: a BioTac SP (24 electrodes, sensor biotac-sp).")  # fmt: skip
@_seed_option
@click.option("--format", "fmt", type=click.Choice(["mcap", "csv"]), default="mcap",
              show_default=True,
              help="csv: per-trial logs as BioTac CSV is published, in the folder -o "
                   "(<object>/<object>_<session>-<movement>-<n>_bio.csv).")  # fmt: skip
@json_option
@raw_viz_options
def sim_biotac(
    output: str,
    objects: str,
    trials: int,
    sessions: int,
    movements: str,
    model: str,
    seed: int,
    fmt: str,
    as_json: bool,
    viz: VizTarget,
) -> None:
    """Simulate Xu 2013's BioTac rig: press, slide and static contact on ten objects.

    \b
    tacticli acquire sim biotac -o biotac-sim.mcap --objects xu2013 --trials 5 --sessions 3 --seed 0
    tacticli acquire sim biotac -o days/ --objects my-objects.yaml --sessions 2
    tacticli acquire sim biotac -o sp.mcap --model sp --trials 3 --sessions 1
    tacticli acquire sim biotac -o logs/ --movements slide --format csv
    """
    from tacticli.sim import resolve_objects, xu_movements

    objs = resolve_objects(objects, "biotac")
    movs = xu_movements(movements.split(","), field="--movements")
    total = len(objs) * len(movs) * trials * sessions
    if fmt == "csv":
        from tacticli.importers.csvlogs import write_biotac_logs
        from tacticli.sim import simulate_biotac

        with progress(range(total), length=total, label="simulating biotac") as bar:
            paths = write_biotac_logs(
                simulate_biotac(objs, movs, trials, sessions, seed), output, lambda: bar.update(1)
            )
        rows = [{"folder": output, "sensor": "biotac", "objects": len(objs), "files": len(paths)}]
        echo_json(rows) if as_json else echo_table(rows)
        return
    _run(
        "biotac",
        total,
        as_json,
        viz,
        output=output,
        objects=objs,
        movements=movs,
        repeats=trials,
        sessions=sessions,
        seed=seed,
        model=model,
    )


acquire.add_command(serial)
