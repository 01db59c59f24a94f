"""``tacticli export``: sessions in other tools' formats."""

from __future__ import annotations

from pathlib import Path

import click

from tacticli.cli._common import echo_json, echo_table, json_option, progress


@click.group("export")
def export() -> None:
    """Write a session in another tool's format (a ROS 2 bag that ros2 bag play reads).

    \b
    tacticli export ros2 day1.mcap -o day1_ros2/
    """


@export.command("ros2")
@click.argument("src", type=click.Path(path_type=Path))
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(path_type=Path),
    help="The bag folder to create (must not exist).",
)
@json_option
def ros2(src: Path, output: Path, as_json: bool) -> None:
    """A ROS 2 bag (MCAP storage, CDR) with tacticli_msgs types and every trial's labels.

    `ros2 bag play`, Foxglove, rosbags and mcap_ros2 read it; the .msg definitions are in the
    bag and in the package (tacticli/ros/msg).

    \b
    tacticli export ros2 day1.mcap -o day1_ros2/
    ros2 bag info day1_ros2/
    """
    from tacticli.ros.export import export_ros2
    from tacticli.store import ReadReport, iter_trials

    reports: list[ReadReport] = []
    with progress(iter_trials(src, reports=reports), label="export") as trials:
        n = export_ros2(trials, output)
    skipped = [p for r in reports for p in r.problems]
    row = {"source": str(src), "output": str(output), "trials": n, "problems": len(skipped)}
    if as_json:
        echo_json({**row, "problem_list": skipped})
        return
    echo_table([row])
    for p in skipped:
        click.echo(f"warning: {p}", err=True)
