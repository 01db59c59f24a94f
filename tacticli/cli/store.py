"""Commands over stored sessions: ``info``, ``validate``, ``recover``."""

from __future__ import annotations

import click

from tacticli.cli._common import OutputFile, echo_json, echo_table, json_option
from tacticli.cli.viz import VizTarget, raw_viz_options
from tacticli.store import recover as recover_file
from tacticli.store import validate as validate_files
from tacticli.store.info import summarize
from tacticli.store.reader import ReadReport


def _counts(d: dict[str, int], limit: int = 12) -> str:
    items = [f"{k} ({v})" for k, v in d.items()]
    more = f", … {len(items) - limit} more" if len(items) > limit else ""
    return ", ".join(items[:limit]) + more


def _report_line(r: ReadReport) -> str:
    if r.intact:
        return f"{r.path}: intact ({r.trials_ok} trials, {r.frames_ok} frames)"
    lost = len(r.trials_incomplete)
    return (
        f"{r.path}: DAMAGED — {r.trials_ok} intact trials, {lost} incomplete, "
        f"{r.spans_damaged} damaged spans ({r.chunks_damaged} chunks lost), "
        f"{r.bytes_unreadable} of {r.bytes_total} bytes "
        f"unreadable, {r.frames_orphaned} frames outside any trial; " + "; ".join(r.problems[:3])
    )


@click.command()
@click.argument("path", type=click.Path())
@json_option
@raw_viz_options
def info(path: str, as_json: bool, viz: VizTarget) -> None:
    """Summarise a session file or a folder of them (--rrd: its raw signals in Rerun).

    With --rrd, a live session (explore, acquire serial) is drawn as its live view drew it.

    \b
    tacticli info scimeca-exp1.mcap
    tacticli info scimeca-exp1.mcap --json
    tacticli info scimeca-exp1.mcap --rrd raw.rrd
    """
    summary = summarize(path)
    viz.log_raw("info", path)
    if as_json:
        echo_json(summary.as_dict())
        return
    rows = [
        {"field": "trials", "value": summary.trials},
        {"field": "sensors", "value": _counts(summary.sensors)},
        {"field": "objects", "value": f"{len(summary.objects)}: {_counts(summary.objects)}"},
        {"field": "movements", "value": f"{len(summary.movements)}: {_counts(summary.movements)}"},
        {
            "field": "morphologies",
            "value": f"{len(summary.morphologies)}: {_counts(summary.morphologies)}",
        },
        {"field": "pairs per session", "value": summary.pairs},
        {"field": "sessions", "value": f"{len(summary.sessions)}: {_counts(summary.sessions)}"},
        {
            "field": "tasks",
            "value": "; ".join(f"{k}: {'/'.join(v)}" for k, v in summary.tasks.items()) or "-",
        },
        {"field": "duration", "value": f"{summary.duration_s:.1f} s of recording"},
    ]
    echo_table(rows)
    click.echo()
    echo_table(
        [
            {"stream": s.name, "frames": s.frames, "rate_hz": s.rate_hz, "trials": s.trials}
            for s in summary.streams
        ]
    )
    for r in summary.reports:
        if not r.intact:
            click.echo(_report_line(r), err=True)


@click.command()
@click.argument("path", type=click.Path())
@json_option
def validate(path: str, as_json: bool) -> None:
    """Say what is intact and what is not; exit 0 only if every file is intact.

    \b
    tacticli validate damaged.mcap
    """
    reports = validate_files(path)
    if as_json:
        echo_json([r.as_dict() for r in reports])
    else:
        for r in reports:
            click.echo(_report_line(r))
    if not all(r.intact for r in reports):
        raise SystemExit(1)


@click.command()
@click.argument("path", type=click.Path())
@click.option(
    "-o", "--output", required=True, type=OutputFile(suffixes=(".mcap",)), help="The finished file."
)
@json_option
def recover(path: str, output: str, as_json: bool) -> None:
    """Rewrite every intact trial of an unfinished or damaged file into a finished one.

    A trial cut short by a crash is kept too, marked incomplete.

    \b
    tacticli recover damaged.mcap -o fixed.mcap
    """
    report = recover_file(path, output)
    if as_json:
        echo_json({"output": output, **report.as_dict()})
        return
    click.echo(_report_line(report))
    click.echo(
        f"wrote {output}: {report.trials_ok} intact trials"
        + (
            f" + {len(report.trials_incomplete)} incomplete (kept, flagged)"
            if report.trials_incomplete
            else ""
        )
    )
