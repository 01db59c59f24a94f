"""``tacticli import``: recordings made elsewhere -> MCAP sessions."""

from __future__ import annotations

from pathlib import Path

import click

from tacticli.cli._common import (
    FiniteFloatRange,
    OutputFile,
    echo_json,
    echo_table,
    json_option,
    progress,
)
from tacticli.cli.viz import VizTarget, raw_viz_options
from tacticli.importers import ImportSummary


def _report(summary: ImportSummary, as_json: bool, viz: VizTarget, output: Path) -> None:
    viz.log_raw("import", output)
    if as_json:
        echo_json(summary.as_dict())
        return
    echo_table(summary.rows())
    click.echo(
        f"{summary.trials} trials from {summary.files_read} files in {summary.seconds:.1f} s",
        err=True,
    )


@click.group("import")
def import_group() -> None:
    """Import recordings made elsewhere (Scimeca HDF5, PHAC-2 .mat, CSV, ROS bags) into MCAP.

    \b
    tacticli import scimeca ../shared/datasets/scimeca2020/experiment_1 -o scimeca-exp1.mcap
    tacticli import phac ../shared/datasets/phac2-hold -o phac2-hold.mcap
    tacticli import csv 'logs/*/*_bio.csv' --sensor biotac \\
        --labels '{object}/{object}_{trial}_bio.csv' -o slides.mcap
    tacticli import rosbag shadow_run.bag -o run.mcap --object mug --movement grasp
    """


# -o of the importers that write one session file
_mcap_output = click.option(
    "-o",
    "--output",
    required=True,
    type=OutputFile(suffixes=(".mcap",), path_type=Path),
    help="A .mcap file.",
)


@import_group.command("scimeca")
@click.argument("src", type=click.Path(path_type=Path))
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(path_type=Path),
    help="A .mcap file (every session in it) or a folder (one <session>.mcap per experiment).",
)
@json_option
@raw_viz_options
def scimeca(src: Path, output: Path, as_json: bool, viz: VizTarget) -> None:
    """Scimeca 2020 CySkin HDF5: an experiment_N folder, or the folder holding several.

    Each experiment is one session named after its folder; trials keep the recording order.

    \b
    tacticli import scimeca ../shared/datasets/scimeca2020/experiment_1 -o exp1.mcap
    tacticli import scimeca ../shared/datasets/scimeca2020 -o scimeca/   # experiment_0.mcap, ...
    """
    from tacticli.importers.scimeca import import_scimeca

    _report(import_scimeca(src, output, progress=progress), as_json, viz, output)


@import_group.command("phac")
@click.argument("src", type=click.Path(path_type=Path))
@_mcap_output
@click.option("--session", default=None, help="Session name (default: the folder's name).")
@json_option
@raw_viz_options
def phac(src: Path, output: Path, session: str | None, as_json: bool, viz: VizTarget) -> None:
    """PHAC-2 BioTac .mat files ({object}_{id}_{trial}_{PROCEDURE}.mat): a folder or one file.

    \b
    tacticli import phac ../shared/datasets/phac2-hold -o phac2-hold.mcap
    """
    from tacticli.importers.phac import import_phac

    _report(import_phac(src, output, session=session, progress=progress), as_json, viz, output)


@import_group.command("csv")
@click.argument("pattern")
@_mcap_output
@click.option(
    "--sensor",
    required=True,
    type=click.Choice(["biotac", "biotac-sp", "cyskin"]),
    help="Sensor that wrote the logs (sets the expected columns); biotac-sp: 24 electrodes, "
    "every other channel optional, ff_/mf_/rf_/lf_/th_ prefixes for the fingers.",
)
@click.option(
    "--labels",
    default=None,
    help="Path pattern naming labels, e.g. '{object}/{object}_{trial}_bio.csv'; {name:d} "
    "matches digits, {name:a} letters ('{object}{trial:d}.csv').",
)
@click.option(
    "--labels-regex",
    default=None,
    help="A Python regex with named groups as labels, e.g. '(?P<object>[a-z]+)(?P<trial>[0-9]+)'.",
)
@click.option(
    "--labels-csv",
    type=click.Path(path_type=Path),
    default=None,
    help="A mapping file: a 'file' column (path relative to it, or a file name), then labels.",
)
@click.option(
    "--columns",
    default=None,
    help="field=glob pairs for unrecognised columns, e.g. 'electrodes=E*,pdc=P,ignore=junk*'.",
)
@click.option(
    "--object", "object_", default=None, help="Object of every file (if not in --labels)."
)
@click.option("--movement", default=None, help="Movement id (if not in --labels).")
@click.option("--morphology", default=None, help="Morphology id (if not in --labels).")
@click.option("--session", default=None, help="Session (if not in --labels; default 0).")
@click.option(
    "--time-unit",
    type=click.Choice(["s", "ms", "us", "ns"]),
    default=None,
    help="Unit of a time column named t/time/timestamp whose file does not say (t_ms, "
    "'time (ms)' or a units row do); default s.",
)
@click.option(
    "--rate-hz",
    type=FiniteFloatRange(min=0, min_open=True),
    default=None,
    help="Frame rate when there is no time column.",
)
@click.option("--stream", default=None, help="Stream name (default biotac/F0 or cyskin/0).")
@click.option(
    "--delimiter", default=None, help="Field delimiter (default: guessed from the header)."
)
@json_option
@raw_viz_options
def csv_(
    pattern: str,
    output: Path,
    sensor: str,
    labels: str | None,
    labels_regex: str | None,
    labels_csv: Path | None,
    columns: str | None,
    object_: str | None,
    movement: str | None,
    morphology: str | None,
    session: str | None,
    time_unit: str | None,
    rate_hz: float | None,
    stream: str | None,
    delimiter: str | None,
    as_json: bool,
    viz: VizTarget,
) -> None:
    """Per-trial CSV files matching a glob (quote it), labels parsed from their paths.

    Any common dialect: , ; tab or | delimiters, a BOM, CRLF, # comments, quoted headers, a
    units row, trailing delimiters, epoch timestamps with 9 decimals (kept exactly).

    \b
    tacticli import csv 'logs/*/*_bio.csv' --sensor biotac \\
        --labels '{object}/{object}_{trial}_bio.csv' -o slides.mcap
    tacticli import csv 'run/*.csv' --sensor cyskin --object cube --columns 'taxels=T*' -o run.mcap
    """
    from tacticli.importers.csv import import_csv

    summary = import_csv(
        pattern,
        output,
        progress=progress,
        sensor=sensor,
        labels=labels,
        labels_regex=labels_regex,
        labels_csv=labels_csv,
        columns=columns,
        object=object_,
        movement=movement,
        morphology=morphology,
        session=session,
        time_unit=time_unit,
        rate_hz=rate_hz,
        stream=stream,
        delimiter=delimiter,
    )
    _report(summary, as_json, viz, output)


@import_group.command("rosbag")
@click.argument("bags", nargs=-1, required=True, type=click.Path(path_type=Path))
@_mcap_output
@click.option(
    "--topic",
    "topics",
    multiple=True,
    help="Read only this topic (repeatable; default: every topic of a known type).",
)
@click.option(
    "--map",
    "maps",
    multiple=True,
    help="TOPIC=STREAM[:ATTR[:UNIT]]: a generic numeric field as cyskin/<m> taxels or "
    "robot/<name> displacement, e.g. '/skin=cyskin/0:data' (repeatable).",
)
@click.option("--object", "object_", default=None, help="Object of every trial (if no labels).")
@click.option("--movement", default=None, help="Movement id of every trial (if no labels).")
@click.option("--morphology", default=None, help="Morphology id (if no labels; default none).")
@click.option("--session", default=None, help="Session name (default: each bag's name).")
@click.option(
    "--labels-from",
    default=None,
    help="A std_msgs/String topic whose JSON (or key=value,...) messages start trials.",
)
@click.option(
    "--trial-gap",
    type=FiniteFloatRange(min=0.0, min_open=True, max=3600.0),
    default=None,
    help="Split trials where no BioTac is in contact for this many seconds.",
)
@click.option(
    "--contact-threshold",
    type=FiniteFloatRange(min=0.0, min_open=True, max=4095.0),
    default=10.0,
    show_default=True,
    help="PDC counts above baseline that mean contact (with --trial-gap).",
)
@json_option
@raw_viz_options
def rosbag(
    bags: tuple[Path, ...],
    output: Path,
    topics: tuple[str, ...],
    maps: tuple[str, ...],
    object_: str | None,
    movement: str | None,
    morphology: str | None,
    session: str | None,
    labels_from: str | None,
    trial_gap: float | None,
    contact_threshold: float,
    as_json: bool,
    viz: VizTarget,
) -> None:
    """ROS 1 .bag files or ROS 2 bag folders (sqlite3 or mcap): BioTacHand, BiotacAll
    (Shadow hand, BioTac SP), JointState, and any numeric field with --map.

    Unplugged fingers (constant or out-of-range values) are reported and left out.

    \b
    tacticli import rosbag shadow_run.bag -o run.mcap --topic /rh/tactile --object mug \\
        --movement grasp
    tacticli import rosbag rosbag2_dir/ -o run.mcap --labels-from /experiment/labels
    """
    from tacticli.importers.rosbag import TopicMap, import_rosbag

    summary, report = import_rosbag(
        bags,
        output,
        progress=progress,
        topics=topics or None,
        maps=[TopicMap.parse(m) for m in maps],
        object=object_,
        movement=movement,
        morphology=morphology,
        session=session,
        labels_from=labels_from,
        trial_gap_s=trial_gap,
        contact_threshold=contact_threshold,
    )
    for line in report.warnings():
        click.echo(f"warning: {line}", err=True)
    if as_json:
        viz.log_raw("import", output)
        echo_json({**summary.as_dict(), "topics": report.topics, "left_out": report.unplugged})
        return
    _report(summary, as_json, viz, output)
