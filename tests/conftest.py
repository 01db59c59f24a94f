from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from tacticli.paths import datasets_dir


@pytest.fixture(scope="session")
def datasets() -> Path:
    """The real shared datasets; every real-data test depends on them being present."""
    d = datasets_dir()
    assert (d / "scimeca2020").is_dir() and (d / "phac2-hold").is_dir(), (
        f"shared datasets not found at {d}; set TACTICLI_SHARED"
    )
    return d


# --- every option exercised (issue 19 part 4): see tests/option_coverage.py ---------------------

_OPTIONS_SEEN: set[tuple[str, str]] = set()


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--option-coverage",
        action="store_true",
        help="check that every tacticli option is passed by some test, even on a partial run",
    )


def pytest_configure(config: pytest.Config) -> None:
    from tests import option_coverage

    option_coverage.install()


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node, error) -> None:
    """xdist controller: gather what a finished worker recorded."""
    seen = getattr(node, "workeroutput", {}).get("tacticli_options_seen", [])
    _OPTIONS_SEEN.update(tuple(pair) for pair in seen)


def _complete_run(config: pytest.Config) -> bool:
    """True when the whole suite was selected and run: no file, -k, -m, --lf, --sw,
    --deselect, --ignore or --ignore-glob narrowing, and not --collect-only."""
    if config.getoption("option_coverage"):
        return True
    narrowed = (
        config.getoption("keyword")
        or config.getoption("markexpr")
        or config.getoption("deselect")
        or config.getoption("lf", False)
        or config.getoption("stepwise", False)
        or config.getoption("ignore", None)
        or config.getoption("ignore_glob", None)
        or config.getoption("collectonly", False)
    )
    root = Path(config.rootpath)
    whole = {root, root / "tests"}
    return not narrowed and all("::" not in a and Path(a).resolve() in whole for a in config.args)


@pytest.hookimpl(trylast=True)
def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    from tests import option_coverage

    config = session.config
    if hasattr(config, "workerinput"):  # an xdist worker: hand the records to the controller
        config.workeroutput["tacticli_options_seen"] = sorted(option_coverage.seen())
        return
    _OPTIONS_SEEN.update(option_coverage.seen())  # this process ran tests too (no -n)
    if dump := os.environ.get("TACTICLI_OPTIONS_SEEN"):  # for working on a part of the suite
        Path(dump).write_text(json.dumps(sorted(_OPTIONS_SEEN), indent=0))
    if session.exitstatus != 0 or not _complete_run(config):
        return
    missing, stale = option_coverage.unexercised(_OPTIONS_SEEN, option_coverage.read_allow_list())
    if not missing and not stale:
        return
    tr = config.pluginmanager.get_plugin("terminalreporter")
    write = tr.write_line if tr else print
    write("")
    for path, opt in missing:
        write(f"option never passed by a test: tacticli {path} {opt}".replace("  ", " "))
    for path, opt in stale:
        write(f"stale entry in {option_coverage.ALLOW_LIST.name}: {path} {opt}")
    write(
        f"{len(missing)} option(s) never passed on a command line, {len(stale)} stale "
        "allow-list entries: add a CLI test that checks the option's effect "
        "(tests/option_coverage.py)"
    )
    if option_coverage.FAIL_SESSION or config.getoption("option_coverage"):
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
