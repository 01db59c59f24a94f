"""The option-coverage check itself (issue 19 part 4; the check runs in tests/conftest.py's
``pytest_sessionfinish`` after a complete run, on the xdist controller once every worker is done).

These tests pin the machinery: what a command line records, how subprocess command lines are
parsed, what counts as missing or stale, and that the allow-list names real options with reasons.
"""

from __future__ import annotations

import click
from click.testing import CliRunner

from tacticli.cli.main import cli
from tests import option_coverage as oc


def test_the_tree_reaches_nested_groups_and_their_options():
    every = oc.every_option()
    assert ("", "--version") in every
    assert ("encode biotac", "--fingers") in every
    assert ("acquire sim cyskin", "--rrd") in every
    assert ("replay identify", "--no-uncorrected") in every
    assert not any(opt == "--help" for _, opt in every)
    paths = {p for p, _ in every}
    assert {"import csv", "explore identify", "run", "validate"} <= paths


def test_a_cli_runner_command_line_records_exactly_the_options_it_passed():
    before = oc.seen()
    res = CliRunner().invoke(cli, ["datasets", "--json"])
    assert res.exit_code == 0, res.output
    new = oc.seen() - before
    assert ("datasets", "--json") in oc.seen()
    assert ("datasets", "--dir") not in new  # its default was used, nothing was passed


def test_a_command_called_without_its_parents_is_recorded_under_its_full_path(tmp_path):
    from tacticli.cli.datasets import datasets

    CliRunner().invoke(datasets, ["--dir", str(tmp_path), "--json"])  # recorded when parsed
    assert ("datasets", "--dir") in oc.seen()


def test_subprocess_command_lines_are_recognised():
    assert oc.tacticli_args(["tacticli", "info", "x"]) == ["info", "x"]
    assert oc.tacticli_args(["/usr/bin/python3", "-m", "tacticli", "run", "r"]) == ["run", "r"]
    assert oc.tacticli_args(["python", "-m", "tacticli.cli.main", "emulate"]) == ["emulate"]
    code = "from tacticli.cli.serial import serial; serial()"
    assert oc.tacticli_args(["python", "-c", code, "p"]) == ["@tacticli.cli.serial:serial", "p"]
    assert oc.tacticli_args(["python", "-c", "print(1)"]) is None
    assert oc.tacticli_args(["rerun", "--port", "1"]) is None


def test_a_recorded_subprocess_line_is_parsed_without_running_it(tmp_path):
    # resilient parsing: nothing is written, only the options are recorded
    out = tmp_path / "never-written.json"
    oc._argvs.append(["fit", "missing.csv", "--task", "t", "-o", str(out), "--half-life", "2"])
    oc._argvs.append(["@tacticli.cli.serial:serial", "/dev/null", "--k-sigma", "4"])
    got = oc.seen()
    assert {("fit", "--half-life"), ("fit", "--task"), ("acquire serial", "--k-sigma")} <= got
    assert not out.exists()


def test_missing_and_stale_entries():
    every = oc.every_option()
    seen = every - {("rank", "--top"), ("fit", "--reg"), ("info", "--spawn")}
    allowed = {
        ("fit", "--reg"): "why",
        ("*", "--spawn"): "needs a display",
        ("rank", "--seed"): "x",
    }
    missing, stale = oc.unexercised(seen, allowed)
    assert missing == [("rank", "--top")]
    assert stale == [("rank", "--seed")]  # allow-listed yet passed by a test
    _, stale = oc.unexercised(seen, {("nope", "--x"): "no such option"})
    assert stale == [("nope", "--x")]


def test_the_allow_list_is_short_and_names_real_options_with_reasons():
    allowed = oc.read_allow_list()
    every = oc.every_option()
    names = {opt for _, opt in every}
    for (path, opt), reason in allowed.items():
        assert (path, opt) in every or (path == "*" and opt in names), (path, opt)
        assert len(reason) > 10, (path, opt)
    # every option has a test now: an entry is a permanent exception with its reason
    assert not [k for k, r in allowed.items() if r.startswith("not yet covered")]
    assert len(allowed) <= 5, allowed


def test_the_recording_leaves_values_alone():
    @click.command()
    @click.option("--n", type=int, default=1)
    def cmd(n):
        click.echo(n * 2)

    assert CliRunner().invoke(cmd, ["--n", "21"]).output == "42\n"
    assert CliRunner().invoke(cmd, []).output == "2\n"


class _Config:
    """The parts of a pytest config that tests/conftest.py's completeness check reads."""

    def __init__(self, root, *args, **options):
        self.rootpath, self.args, self.options = root, [str(a) for a in args], options

    def getoption(self, name, default=None):
        return self.options.get(name, default)


def test_only_a_complete_run_can_fail_on_an_unexercised_option(tmp_path, monkeypatch):
    from tests.conftest import _complete_run

    root = tmp_path
    (root / "tests" / "cli").mkdir(parents=True)
    monkeypatch.chdir(root)
    assert _complete_run(_Config(root, "tests"))  # `bash tests/run.sh`: the testpaths
    assert _complete_run(_Config(root, root))
    assert not _complete_run(_Config(root, "tests/cli"))  # one folder or file
    assert not _complete_run(_Config(root, "tests/cli/test_x.py::test_y"))
    for narrowing in (
        {"keyword": "rrd"},
        {"markexpr": "slow"},
        {"deselect": ["tests/a.py::b"]},
        {"lf": True},
        {"stepwise": True},
        {"ignore": ["tests/viz"]},
        {"ignore_glob": ["*browser*"]},
        {"collectonly": True},
    ):
        assert not _complete_run(_Config(root, "tests", **narrowing)), narrowing
    # --option-coverage checks whatever ran
    assert _complete_run(_Config(root, "tests/cli", option_coverage=True))
