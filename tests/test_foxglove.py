"""docs/foxglove-layout.json is current, and every path it plots exists in real sessions."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from mcap.reader import make_reader

from tacticli.foxglove import layout_json, plots
from tacticli.store import read_trials, schemas
from tests.store.conftest import make_trials, write_session

DOC = Path(__file__).resolve().parent.parent / "docs" / "foxglove-layout.json"
PATH_RE = re.compile(r"^(?P<topic>/[\w/]+)\.(?P<field>\w+)(\[(?P<index>\d+)\])?$")


def test_committed_layout_is_current():
    assert DOC.read_text() == layout_json(), "run: python -m tacticli.foxglove > " + str(DOC)


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("fox") / "s.mcap"
    write_session(path, make_trials(n=2, frames=20))  # BioTac F0, CySkin 0 and displacement
    return path


def test_every_plotted_path_exists_in_a_session(session):
    with open(session, "rb") as fh:
        summary = make_reader(fh).get_summary()
    topics = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    trial = read_trials(session)[0]
    for title, series in plots().items():
        for s in series:
            m = PATH_RE.match(s["value"])
            assert m, s["value"]
            topic, field = m["topic"], m["field"]
            assert topic in topics, (title, topic)
            msg = schemas.MESSAGE_CLASSES[topics[topic]].DESCRIPTOR
            assert field in msg.fields_by_name, (title, field)
            if m["index"] is not None:
                stream = next(k for k in trial.streams if topic.startswith(f"/{k}"))
                values = trial.streams[stream].fields
                column = values.get(field, values.get("disp_mm"))
                assert int(m["index"]) < column.shape[1], (title, s["value"])
