from __future__ import annotations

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
