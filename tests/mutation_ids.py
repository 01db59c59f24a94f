"""pytest plugin loaded by tests/mutation.sh only: plain parameter ids.

mutmut hands each mutant's covering tests back to pytest by node id, and pytest cannot find a
node whose id it escaped (bytes, newlines, backslashes: ``[\\x01\\x00]``). Values whose default
id is not plain get ``<argname>-<crc32 of repr>``, the same in every run.
"""

from __future__ import annotations

import re
import zlib
from typing import Any

_PLAIN = re.compile(r"[\w.+-]*")


def pytest_make_parametrize_id(config: Any, val: object, argname: str) -> str | None:
    if val is None or isinstance(val, (bool, int, float)):
        return None
    if isinstance(val, str) and _PLAIN.fullmatch(val):
        return None
    return f"{argname}-{zlib.crc32(repr(val).encode()):08x}"
