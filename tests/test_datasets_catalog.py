from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from click.testing import CliRunner

import tacticli.datasets_catalog as catalog
from tacticli.cli.main import cli
from tacticli.errors import FormatError
from tacticli.importers.phac import parse_name

NAMES = ["phac2-hold", "scimeca2020", "sim-biotac", "sim-cyskin"]


def test_every_known_dataset_has_a_card():
    cards = catalog.list_cards()
    assert [c.name for c in cards] == NAMES
    for c in cards:
        assert c.title and c.summary and c.import_command.startswith("tacticli ")
        assert c.license_status in {"none", "generated"}
        assert c.raw["channels"]
    recorded = [c for c in cards if c.kind == "recorded"]
    assert {c.name for c in recorded} == {"phac2-hold", "scimeca2020"}
    for c in recorded:
        assert c.license_status == "none"
        assert "No license file" in c.license_note  # said plainly
        assert c.raw["source"]["url"].startswith("https://github.com/")


def test_packaged_copies_match_the_canonical_cards():
    canonical = catalog.cards_dir()
    assert canonical is not None and canonical.name == "datasets"
    packaged = catalog.package_cards_dir()
    names = sorted(p.name for p in canonical.glob("*.yaml"))
    assert names == sorted(p.name for p in packaged.glob("*.yaml")), (
        "copy datasets/*.yaml to tacticli/data/datasets/"
    )
    for name in names:
        assert (canonical / name).read_bytes() == (packaged / name).read_bytes(), (
            f"tacticli/data/datasets/{name} differs from datasets/{name}: copy it over"
        )


def test_installed_package_reads_its_own_copies(monkeypatch):
    monkeypatch.setattr(catalog, "cards_dir", lambda: None)
    cards = catalog.list_cards()
    assert [c.name for c in cards] == NAMES
    assert all(c.path.startswith("tacticli/data/datasets/") for c in cards)


def test_recorded_counts_match_the_data(datasets):
    sc = catalog.get_card("scimeca2020")
    for exp, n in sc.trials.items():
        folder = datasets / "scimeca2020" / exp
        info = json.loads((folder / "experiment_info.json").read_text())
        assert n == len(list(folder.glob("*.h5"))) == len(info["motion_stack"])
        assert sorted(sc.labels["object"]) == sorted(info["objects"])
        assert sorted(sc.raw["morphologies"]) == sorted({a[3] for a in info["actions"]})
    ph = catalog.get_card("phac2-hold")
    files = sorted((datasets / "phac2-hold").glob("*.mat"))
    assert ph.trials == {"phac2-hold": len(files)} == {"phac2-hold": 60}
    assert sorted(ph.labels["object"]) == sorted({parse_name(f)["object"] for f in files})
    assert ph.raw["source"]["local_path"] == "phac2-hold"


def test_cli_lists_and_shows(run_cli):
    r = run_cli("datasets")
    assert r.exit_code == 0, r.output
    lines = r.output.splitlines()
    assert lines[0].split()[:4] == ["name", "kind", "sensor", "trials"]
    rows = {ln.split()[0]: ln.split() for ln in lines[2:]}
    assert sorted(rows) == NAMES
    assert rows["scimeca2020"][3] == "3240" and rows["phac2-hold"][3] == "60"
    r = run_cli("datasets", "--json")
    assert [c["name"] for c in json.loads(r.output)] == NAMES
    r = run_cli("datasets", "scimeca2020")
    assert r.exit_code == 0 and "no license file" in r.output.lower()
    assert re.search(r"^name: scimeca2020$", r.output, re.M)
    r = run_cli("datasets", "phac2-hold", "--json")
    assert json.loads(r.output)["trials"] == {"phac2-hold": 60}
    r = run_cli("datasets", "nope")
    assert r.exit_code == 2 and "unknown dataset; expected one of phac2-hold" in r.output


def test_bad_cards_name_file_and_field(tmp_path, run_cli):
    good = (catalog.cards_dir() / "phac2-hold.yaml").read_text()
    (tmp_path / "phac2-hold.yaml").write_text(good.replace("\nlicense:", "\nlicence:"))
    with pytest.raises(FormatError, match=r"phac2-hold\.yaml: license: missing required field"):
        catalog.list_cards(tmp_path)
    r = run_cli("datasets", "--dir", tmp_path)
    assert r.exit_code == 2 and "license: missing required field" in r.output
    assert "Traceback" not in r.output
    (tmp_path / "phac2-hold.yaml").write_text(good.replace("name: phac2-hold", "name: other"))
    with pytest.raises(FormatError, match="name: expected the file's name"):
        catalog.list_cards(tmp_path)
    (tmp_path / "phac2-hold.yaml").write_text("name: [unclosed")
    with pytest.raises(FormatError, match="not valid YAML"):
        catalog.list_cards(tmp_path)


@pytest.fixture
def run_cli():
    def invoke(*args: str | Path):
        return CliRunner().invoke(cli, [str(a) for a in args])

    return invoke
