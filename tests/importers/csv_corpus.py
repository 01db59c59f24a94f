"""The CSV dialect corpus: one BioTac trial written the ways labs write CSV.

Every file holds the same 25 frames (``CANON``); importing any of them must give these arrays bit
for bit. The files are committed in ``tests/data/csv/`` so that a reader can see each dialect;
``test_csv_dialects.py`` regenerates them and checks that the committed bytes are exactly these.
Regenerate with ``python -m tests.importers.csv_corpus``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

CORPUS = Path(__file__).resolve().parents[1] / "data" / "csv"
N = 25
T0_NS = 1_700_000_000_123_456_789  # epoch ns: 9 decimals in seconds, more than a float keeps


def canon() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(20131)
    return {
        "t_ns": T0_NS + np.arange(N, dtype=np.int64) * 10_000_000 + rng.integers(0, 999, N),
        "electrodes": rng.integers(0, 4096, (N, 19)).astype(np.uint16),
        "pdc": rng.integers(0, 4096, N).astype(np.uint16),
        "tac": rng.integers(0, 4096, N).astype(np.uint16),
        "tdc": rng.integers(0, 4096, N).astype(np.uint16),
        "pac": rng.integers(0, 4096, (N, 22)).astype(np.uint16),
    }


CANON = canon()


def _seconds(ns: int, comma: bool = False) -> str:
    s = f"{ns // 1_000_000_000}.{ns % 1_000_000_000:09d}"
    return s.replace(".", ",") if comma else s


def _table(
    time_name: str,
    e: Callable[[int], str],
    pac: Callable[[int], str],
    time: Callable[[int], str] = _seconds,
    order: str = "published",
) -> tuple[list[str], list[list[str]]]:
    c = CANON
    scal = ["tdc", "tac", "pdc"]
    if order == "published":  # timestamp, tdc, tac, pdc, pac1..22, ele1..19
        names = [time_name, *scal, *(pac(i) for i in range(1, 23)), *(e(i) for i in range(1, 20))]
    else:
        names = [time_name, *(e(i) for i in range(1, 20)), *scal, *(pac(i) for i in range(1, 23))]
    rows = []
    for k in range(N):
        vals = {time_name: time(int(c["t_ns"][k]))}
        vals |= {s: str(c[s][k]) for s in scal}
        vals |= {pac(i): str(c["pac"][k, i - 1]) for i in range(1, 23)}
        vals |= {e(i): str(c["electrodes"][k, i - 1]) for i in range(1, 20)}
        rows.append([vals[n] for n in names])
    return names, rows


def _join(names, rows, d=",", nl="\n", tail="", head_tail=None, quote=False) -> str:
    q = (lambda s: f'"{s}"') if quote else (lambda s: s)
    ht = tail if head_tail is None else head_tail
    lines = [d.join(q(n) for n in names) + ht] + [d.join(r) + tail for r in rows]
    return nl.join(lines) + nl


def dialects() -> dict[str, bytes]:
    """file name -> bytes. Names say what is special about each."""
    out: dict[str, bytes] = {}
    names, rows = _table("timestamp", lambda i: f"ele{i}", lambda i: f"pac{i}")
    out["published_biotac_trailing_comma.csv"] = _join(names, rows, tail=",").encode()
    out["trailing_on_header_too.csv"] = _join(names, rows, tail=",", head_tail=",").encode()

    names, rows = _table("time", lambda i: f"E{i}", lambda i: f"PAC_{i}", order="grouped")
    out["bom_crlf.csv"] = b"\xef\xbb\xbf" + _join(names, rows, nl="\r\n").encode()

    names, rows = _table("t", lambda i: f"electrode_{i}", lambda i: f"pac_{i:02d}")
    body = _join(names, rows).splitlines()
    body = ["# BioTac log, rig 2", "# operator: A. N. Other", "", body[0], *body[1:10]]
    body += ["# -- pause --", "", *_join(names, rows).splitlines()[10:]]
    out["comments_and_blank_lines.csv"] = ("\n".join(body) + "\n").encode()

    names, rows = _table("Timestamp", lambda i: f"Electrode {i}", lambda i: f"PAC {i}")
    names = [n.replace(" ", "_") for n in names]
    out["quoted_header.csv"] = _join(names, rows, quote=True).encode()

    names, rows = _table(
        "time", lambda i: f"e{i}", lambda i: f"pac{i}", time=lambda ns: _seconds(ns, comma=True)
    )
    out["semicolon_decimal_comma.csv"] = _join(names, rows, d=";").encode()

    names, rows = _table("time", lambda i: f"ele_{i}", lambda i: f"pac{i}")
    out["tab_delimited.csv"] = _join(names, rows, d="\t").encode()

    ms = lambda ns: f"{(ns - T0_NS) // 1_000_000}.{(ns - T0_NS) % 1_000_000:06d}"  # noqa: E731
    names, rows = _table("time", lambda i: f"E{i}", lambda i: f"PAC{i}", time=ms)
    units = ["ms"] + ["ADC"] * (len(names) - 1)
    text = _join(names, rows).splitlines()
    out["units_row.csv"] = ("\n".join([text[0], ",".join(units), *text[1:]]) + "\n").encode()

    us = lambda ns: str((ns - T0_NS) // 1000)  # noqa: E731
    names, rows = _table("time", lambda i: f"ele{i}", lambda i: f"pac{i}", time=us)
    names = ["time (us)"] + [f"{n} [counts]" for n in names[1:]]
    out["units_in_names.csv"] = _join(names, rows).encode()

    names, rows = _table("t_ns", lambda i: f"e{i}", lambda i: f"pac{i}", time=str)
    out["savetxt_commented_header.csv"] = ("# " + _join(names, rows)).encode()

    names, rows = _table("timestamp", lambda i: f"E{i}", lambda i: f"PAC_{i}")
    out["excel_utf16_tab.csv"] = b"\xff\xfe" + _join(names, rows, d="\t", nl="\r\n").encode(
        "utf-16-le"
    )
    return out


# files in ms and us count from T0; the one in whole us cannot hold the ns
TIME_ORIGIN = {"units_row.csv": T0_NS, "units_in_names.csv": T0_NS}
RESOLUTION_NS = {"units_in_names.csv": 1000}


def device_ns(name: str) -> np.ndarray:
    """The device times (ns) file ``name`` holds."""
    step = RESOLUTION_NS.get(name, 1)
    return (CANON["t_ns"] - TIME_ORIGIN.get(name, 0)) // step * step


def write(folder: Path) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name, data in dialects().items():
        p = folder / name
        p.write_bytes(data)
        paths.append(p)
    return paths


if __name__ == "__main__":
    for p in write(CORPUS):
        print(p)
