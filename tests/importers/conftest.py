"""Real-data imports done once per test session (each takes a few seconds)."""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path

import pytest
from click.testing import CliRunner

from tacticli.cli.main import cli
from tacticli.importers import ImportSummary
from tacticli.importers.phac import import_phac
from tacticli.importers.scimeca import import_scimeca


@dataclass(frozen=True)
class Imported:
    path: Path
    summary: ImportSummary


@pytest.fixture(scope="session")
def scimeca_exp1(datasets: Path, tmp_path_factory: pytest.TempPathFactory) -> Imported:
    out = tmp_path_factory.mktemp("scimeca") / "exp1.mcap"
    return Imported(out, import_scimeca(datasets / "scimeca2020" / "experiment_1", out))


@pytest.fixture(scope="session")
def phac_hold(datasets: Path, tmp_path_factory: pytest.TempPathFactory) -> Imported:
    out = tmp_path_factory.mktemp("phac") / "phac2-hold.mcap"
    return Imported(out, import_phac(datasets / "phac2-hold", out))


def tiny_scimeca(datasets: Path, root: Path, n: int = 6) -> Path:
    """A parent folder with both experiments cut to their first ``n`` recorded touches."""
    for exp in ("experiment_0", "experiment_1"):
        src = datasets / "scimeca2020" / exp
        dst = root / exp
        dst.mkdir(parents=True)
        info = json.loads((src / "experiment_info.json").read_text())
        info["motion_stack"] = info["motion_stack"][-n:]  # the end of the stack is recorded first
        (dst / "experiment_info.json").write_text(json.dumps(info))
        for obj, _pos, action, sample in info["motion_stack"]:
            name = f"{obj}_{action[0]}_{sample}.h5"
            shutil.copy(src / name, dst / name)
    return root


@pytest.fixture
def run():
    """Invoke the CLI; returns click's Result (exit code, output)."""

    def invoke(*args: str):
        return CliRunner().invoke(cli, [str(a) for a in args])

    return invoke
