"""Dataset cards: one YAML per known dataset (source, license status, channels, labels, counts).

The canonical cards live in the repository's ``datasets/`` folder; an installed package carries
copies in ``tacticli/data/datasets/`` (a test keeps the two identical). A checkout's cards win.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from tacticli.errors import FormatError, InputError
from tacticli.yamlfile import loads, read_text

REPO_ROOT = Path(__file__).resolve().parent.parent
REQUIRED = ("name", "title", "kind", "sensor", "summary", "source", "license", "channels")
REQUIRED += ("labels", "trials", "import")
KINDS = ("recorded", "simulated")


@dataclass(frozen=True)
class DatasetCard:
    """One dataset card; ``raw`` is the whole YAML mapping."""

    name: str
    title: str
    kind: str
    sensor: str
    summary: str
    license_status: str
    license_note: str
    trials: Mapping[str, Any]
    labels: Mapping[str, Any]
    import_command: str
    path: str = ""
    raw: Mapping[str, Any] = field(default_factory=dict, repr=False)
    text: str = field(default="", repr=False)

    @property
    def n_trials(self) -> int | None:
        """Total recorded trials, or None when the count depends on options (simulators)."""
        counts = list(self.trials.values())
        if counts and all(isinstance(c, int) for c in counts):
            return sum(counts)
        return None

    def row(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "kind": self.kind,
            "sensor": self.sensor,
            "trials": self.n_trials if self.n_trials is not None else "-",
            "sessions": len(self.trials) if self.kind == "recorded" else "-",
            "tasks": ",".join(self.labels),
            "license": self.license_status,
            "import": self.import_command,
        }

    def as_dict(self) -> dict[str, Any]:
        return {**dict(self.raw), "path": self.path}


def load_card(path: str | os.PathLike[str], text: str | None = None) -> DatasetCard:
    """Parse and check one card; errors name the file and the field."""
    text = read_text(path) if text is None else text
    data = loads(text, str(path))  # the safe, bounded reader: its errors name file:line:column
    if not isinstance(data, dict):
        raise FormatError("expected a mapping of card fields", path=path)
    for key in REQUIRED:
        if key not in data or data[key] in (None, ""):
            raise FormatError("missing required field", path=path, field=key)
    if data["kind"] not in KINDS:
        raise FormatError(f"expected one of {', '.join(KINDS)}", path=path, field="kind")
    lic = data["license"]
    if not isinstance(lic, dict) or not lic.get("status") or not lic.get("note"):
        raise FormatError("expected a mapping with status and note", path=path, field="license")
    for key in ("trials", "labels", "source"):
        if not isinstance(data[key], dict):
            raise FormatError("expected a mapping", path=path, field=key)
    if not isinstance(data["channels"], list) or not all(
        isinstance(c, dict) and "stream" in c and "field" in c for c in data["channels"]
    ):
        raise FormatError("expected a list of {stream, field, ...}", path=path, field="channels")
    stem = Path(path).stem
    if str(data["name"]) != stem:
        raise FormatError(f"expected the file's name {stem!r}", path=path, field="name")
    return DatasetCard(
        name=str(data["name"]),
        title=str(data["title"]),
        kind=str(data["kind"]),
        sensor=str(data["sensor"]),
        summary=" ".join(str(data["summary"]).split()),
        license_status=str(lic["status"]),
        license_note=" ".join(str(lic["note"]).split()),
        trials=dict(data["trials"]),
        labels=dict(data["labels"]),
        import_command=str(data["import"]),
        path=str(path),
        raw=data,
        text=text,
    )


def cards_dir() -> Path | None:
    """The checkout's ``datasets/`` folder when running from a source tree, else None."""
    d = REPO_ROOT / "datasets"
    if (REPO_ROOT / "pyproject.toml").is_file() and d.is_dir() and any(d.glob("*.yaml")):
        return d
    return None


def list_cards(directory: str | os.PathLike[str] | None = None) -> list[DatasetCard]:
    """Every card, sorted by name: from ``directory``, the checkout, or the package data."""
    d = Path(directory) if directory is not None else cards_dir()
    if d is not None:
        if not d.is_dir():
            raise InputError("no such folder", path=d)
        files = sorted(d.glob("*.yaml"))
        if not files:
            raise InputError("folder holds no .yaml dataset cards", path=d)
        return [load_card(f) for f in files]
    pkg = resources.files("tacticli") / "data" / "datasets"
    entries = sorted((e for e in pkg.iterdir() if e.name.endswith(".yaml")), key=lambda e: e.name)
    return [load_card(f"tacticli/data/datasets/{e.name}", e.read_text()) for e in entries]


def get_card(name: str, directory: str | os.PathLike[str] | None = None) -> DatasetCard:
    cards = {c.name: c for c in list_cards(directory)}
    if name not in cards:
        raise InputError(f"unknown dataset; expected one of {', '.join(cards)}", field=name)
    return cards[name]


def package_cards_dir() -> Path:
    """Where the packaged copies live in a source tree (``tacticli/data/datasets``)."""
    return Path(__file__).resolve().parent / "data" / "datasets"
