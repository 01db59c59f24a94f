"""Reading small YAML files the user wrote (object sets, plans, grids) with one-line errors."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from tacticli.errors import FormatError, InputError


def load_yaml(path: str | os.PathLike[str], what: str = "") -> Any:
    """The parsed document; a missing file or bad YAML raises a one-line error naming the file."""
    import yaml

    p = Path(path)
    try:
        return yaml.safe_load(p.read_text())
    except OSError as exc:
        label = f"cannot read {what}" if what else "cannot read"
        raise InputError(f"{label}: {exc.strerror}", path=p) from exc
    except yaml.YAMLError as exc:
        raise FormatError(f"not valid YAML: {exc}".splitlines()[0], path=p) from exc
