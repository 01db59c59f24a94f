"""One CSV file as labs write it: dialect, header, units, columns (pyarrow.csv), exact values.

What is accepted (each is tested by a file of its own in ``tests/data/csv/``):

- UTF-8 with or without a BOM, UTF-16 with a BOM (Excel's "Unicode text"); LF, CRLF or CR lines.
- ``#`` comment lines anywhere (a last comment line just above a header-less table is its header,
  as ``numpy.savetxt`` writes it); blank lines.
- Delimiter ``,``, ``;``, tab or ``|``: the most frequent one in the header line unless given.
- Quoted header names; ``name (unit)`` / ``name [unit]`` headers; a units row right under the
  header (a row with no number in it).
- A trailing delimiter on every row (or on the header only): the empty last column is dropped.
- Decimal commas in ``;``- or tab-delimited files.
- Times as integers, decimals of any length (converted to integer ns exactly, never through a
  float: epoch seconds with 9 decimals keep every nanosecond) or ISO 8601 date-times.

Parsing is pyarrow's multi-format CSV reader (one thread per file; files are small), with every
value column typed by pyarrow and the time column kept as text. Errors name the file, the line
(as an editor numbers it) and the column.
"""

from __future__ import annotations

import csv
import hashlib
import io
import re
from collections.abc import Sequence
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv

from tacticli.errors import FormatError, InputError

TIME_UNITS: dict[str, int] = {"s": 1_000_000_000, "ms": 1_000_000, "us": 1_000, "ns": 1}
UNIT_SPELLINGS = {
    "s": "s", "sec": "s", "secs": "s", "second": "s", "seconds": "s",
    "ms": "ms", "msec": "ms", "millisecond": "ms", "milliseconds": "ms",
    "us": "us", "µs": "us", "μs": "us", "usec": "us", "microsecond": "us", "microseconds": "us",
    "ns": "ns", "nsec": "ns", "nanosecond": "ns", "nanoseconds": "ns",
}  # fmt: skip
DELIMITERS = (",", ";", "\t", "|")
_BOMS = ((b"\xef\xbb\xbf", "utf-8"), (b"\xff\xfe", "utf-16"), (b"\xfe\xff", "utf-16"))
_UNIT_SUFFIX = re.compile(r"^(.*?)\s*[(\[]\s*([^()\[\]]*?)\s*[)\]]$")
_NUMBER = re.compile(
    r"^[+-]?(\d+([.,]\d*)?|[.,]\d+)([eE][+-]?\d+)?$|^[+-]?(nan|inf|infinity)$", re.I
)
_MAX_NS = np.iinfo(np.int64).max


@dataclass(frozen=True)
class CsvFile:
    """A parsed file. ``header`` (C,) clean column names; ``units`` (C,) per column ('' if
    none); ``table`` the values (C columns, in header order), ``delimiter``; ``lines`` (N,)
    the 1-based line number of each data row."""

    path: Path
    header: list[str]
    units: list[str]
    table: pa.Table
    delimiter: str
    lines: np.ndarray

    @property
    def n_rows(self) -> int:
        return self.table.num_rows

    def line(self, row: int) -> int:
        return int(self.lines[row])


def _decode(data: bytes, path: Path) -> str:
    for bom, enc in _BOMS:
        if data.startswith(bom):
            try:
                return data[len(bom) :].decode(enc if enc == "utf-8" else "utf-16")
            except UnicodeDecodeError as exc:
                raise FormatError(f"not readable as {enc} text ({exc})", path=path) from exc
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")  # a stray degree sign or µ in a header of an old logger


def _is_number(s: str) -> bool:
    return bool(_NUMBER.match(s.strip()))


def _split(line: str, delimiter: str) -> list[str]:
    return next(csv.reader([line], delimiter=delimiter), [])


def _clean_name(raw: str) -> tuple[str, str]:
    name = raw.strip().strip("\ufeff").strip()
    m = _UNIT_SUFFIX.match(name)
    # a unit has a letter in it; ``elec[01]`` is an index, part of the name
    if m and m.group(1) and re.search(r"[^\W\d_]", m.group(2)):
        return m.group(1).strip(), m.group(2).strip()
    return name, ""


def guess_delimiter(line: str) -> str:
    counts = [line.count(d) for d in DELIMITERS]
    return DELIMITERS[int(np.argmax(counts))] if max(counts) else ","


@dataclass(frozen=True)
class Preamble:
    """What precedes the values: clean ``header`` names and ``units``, the ``delimiter``,
    whether rows end in a ``trailing`` delimiter, and the ``body`` bytes whose first line is
    line ``first_line`` of the file (comment lines blanked, so line numbers stay); ``sha256``
    is ``importers.content_hash`` of the file, from the bytes read here (no second read)."""

    path: Path
    header: list[str]
    units: list[str]
    delimiter: str
    trailing: bool
    body: bytes
    first_line: int
    sha256: str = ""


def _lines_from(data: bytes, pos: int):
    """(next position, raw line without its newline) from ``pos``."""
    end = data.find(b"\n", pos)
    end = len(data) if end < 0 else end
    return end + 1, data[pos:end]


def scan(path: str | Path, delimiter: str | None = None) -> Preamble:
    """Read a file's preamble (module docstring); errors name the file and the line."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError as exc:
        raise InputError("no such file", path=path) from exc
    except OSError as exc:
        raise FormatError(f"not a readable file ({exc})", path=path) from exc
    digest = hashlib.sha256(data).hexdigest()[:16]
    head = data[:4096]
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    elif data.startswith((b"\xff\xfe", b"\xfe\xff")) or (b"\r" in head and b"\n" not in head):
        # UTF-16, or old-Mac CR-only lines: normalise to UTF-8 with LF
        data = _decode(data, path).replace("\r\n", "\n").replace("\r", "\n").encode("utf-8")
    pos, line_no, last_comment, header_line = 0, 0, None, None
    while pos < len(data):
        pos, raw = _lines_from(data, pos)
        line_no += 1
        text = _decode(raw, path).rstrip("\r")
        stripped = text.strip()
        if stripped.startswith("#"):
            last_comment = stripped.lstrip("#").strip()
        elif stripped:
            header_line = text
            break
    if header_line is None:
        raise FormatError("expected a header row", path=path)
    if delimiter is None:
        delimiter = guess_delimiter(header_line)
    fields = _split(header_line, delimiter)
    body_start, first_line = pos, line_no + 1
    if all(_is_number(c) for c in fields if c.strip()):
        # no header row: a commented header just above, as numpy.savetxt writes it
        prev = _split(last_comment, delimiter) if last_comment else []
        if len([c for c in prev if c.strip()]) != len([c for c in fields if c.strip()]):
            raise FormatError(
                f"line {line_no}: expected a header row of column names, got numbers",
                path=path,
                field=f"line {line_no}",
            )
        fields, body_start, first_line = prev, pos - len(raw) - 1, line_no
    cleaned = [_clean_name(c) for c in fields]
    names, units = [n for n, _ in cleaned], [u for _, u in cleaned]
    # a units row right under the header: cells, none of them a number
    nxt_pos, nxt = _lines_from(data, body_start)
    nxt_text = _decode(nxt, path).rstrip("\r")
    if nxt_text.strip() and not nxt_text.strip().startswith("#"):
        cells = _split(nxt_text, delimiter)
        if any(c.strip() for c in cells) and not any(_is_number(c) for c in cells):
            cells += [""] * max(0, len(units) - len(cells))
            units = [
                u or c.strip().strip("()[]").strip() for u, c in zip(units, cells, strict=False)
            ]
            body_start, first_line = nxt_pos, first_line + 1
    body = data[body_start:]
    if b"#" in body:  # comment lines become blank lines: pyarrow skips them, line numbers stay
        body = re.sub(rb"(?m)^[ \t]*#[^\n]*", b"", body)
    trailing = False
    if len(names) > 1 and names[-1] == "":  # the header ends in a delimiter
        names, units, trailing = names[:-1], units[:-1], True
    first = _first_row(body, delimiter)
    if first is not None and len(first) == len(names) + 1 and not first[-1].strip():
        trailing = True  # every row ends in a delimiter (BioTac logs as published)
    elif first is not None and trailing and len(first) == len(names):
        trailing = False  # only the header did
    dup = sorted({n for n in names if n and names.count(n) > 1})
    if dup:
        raise FormatError(f"duplicate column {dup[0]!r}", path=path, field=dup[0])
    empty = [i for i, n in enumerate(names) if not n]
    if empty:
        raise FormatError(f"column {empty[0] + 1} has no name", path=path, field="header")
    return Preamble(path, names, units, delimiter, trailing, body, first_line, digest)


def read_values(pre: Preamble, text_columns: Sequence[int] = ()) -> CsvFile:
    """The values under a preamble, typed by pyarrow; ``text_columns`` stay text (times)."""
    names, path = pre.header, pre.path
    keys = [f"c{i}" for i in range(len(names))] + (["trailing"] if pre.trailing else [])
    table = _parse(pre, keys, {keys[i]: pa.string() for i in text_columns})
    if pre.trailing:
        tail = table.column("trailing")
        if not _all_blank(tail):
            row = _first_not_blank(tail)
            line = _line_of(pre.body, pre.first_line, row)
            raise FormatError(
                f"line {line} has {len(names) + 1} values, the header has {len(names)}",
                path=path,
                field=f"line {line}",
            )
        table = table.drop_columns(["trailing"])
    if table.num_rows == 0:
        raise FormatError("expected at least one data row", path=path)
    lines = _line_numbers(pre.body, pre.first_line, table.num_rows)
    return CsvFile(path, names, pre.units, table, pre.delimiter, lines)


def read_csv_file(
    path: str | Path, delimiter: str | None = None, text_columns: Sequence[int] = ()
) -> CsvFile:
    """Preamble and values of one file in one call."""
    return read_values(scan(path, delimiter), text_columns)


def _first_row(body: bytes, delimiter: str) -> list[str] | None:
    for raw in body.split(b"\n", 64)[:64]:
        text = raw.decode("utf-8", "replace").rstrip("\r")
        if text.strip():
            return _split(text, delimiter)
    return None


def _all_blank(col: pa.ChunkedArray) -> bool:
    if pa.types.is_string(col.type) or pa.types.is_large_string(col.type):
        return bool(pc.all(pc.equal(pc.utf8_trim_whitespace(col.fill_null("")), "")).as_py())
    return col.null_count == len(col)


def _first_not_blank(col: pa.ChunkedArray) -> int:
    vals = col.to_pylist()
    return next(i for i, v in enumerate(vals) if v is not None and str(v).strip())


def _line_numbers(body: bytes, first_line: int, n: int) -> np.ndarray:
    """1-based line of every data row (pyarrow skips blank lines; values hold no newline)."""
    if (
        b"\n\n" not in body
        and not re.search(rb"\n[ \t\r]*\n", body)
        and not body.startswith((b"\n", b"\r\n"))
    ):
        return first_line + np.arange(n)
    lines = body.split(b"\n")
    full = np.flatnonzero([bool(x.strip()) for x in lines])
    return first_line + full[:n]


def _line_of(body: bytes, first_line: int, row: int) -> int:
    return int(_line_numbers(body, first_line, row + 1)[row])


def _parse(pre: Preamble, keys: list[str], types: dict[str, Any]) -> pa.Table:
    try:
        return pacsv.read_csv(
            io.BytesIO(pre.body),
            read_options=pacsv.ReadOptions(column_names=keys, use_threads=False),
            parse_options=pacsv.ParseOptions(delimiter=pre.delimiter),
            convert_options=pacsv.ConvertOptions(
                column_types=types,
                null_values=[""],
                strings_can_be_null=True,
                quoted_strings_can_be_null=True,
            ),
        )
    except pa.ArrowInvalid as exc:
        # find the line as a person would, with the csv module (only on this error path)
        for i, row in enumerate(pre.body.decode("utf-8", "replace").split("\n")):
            if not row.strip():
                continue
            cells = _split(row.rstrip("\r"), pre.delimiter)
            if len(cells) != len(keys):
                line = pre.first_line + i
                raise FormatError(
                    f"line {line} has {len(cells)} values, the header has {len(pre.header)}",
                    path=pre.path,
                    field=f"line {line}",
                ) from None
        raise FormatError(f"not a readable CSV table ({exc})", path=pre.path) from None


# -------------------------------------------------------------------------- value conversion
def integer_block(f: CsvFile, cols: Sequence[int], dtype: Any) -> np.ndarray:
    """(N, len(cols)) exact integers of ``dtype``; one check for the usual all-integer case,
    column by column (and line by line in the message) otherwise."""
    arrs = [f.table.column(c) for c in cols]
    if all(pa.types.is_integer(a.type) and not a.null_count for a in arrs):
        v = np.column_stack([a.to_numpy() for a in arrs])
        info = np.iinfo(dtype)
        if not v.size or (v.min() >= info.min and v.max() <= info.max):
            return v.astype(dtype)
    return np.column_stack([integers(f, c, dtype) for c in cols])


def integers(f: CsvFile, col: int, dtype: Any) -> np.ndarray:
    """Column ``col`` as exact integers of ``dtype`` (raw ADC counts); errors name the line."""
    name, arr = f.header[col], f.table.column(col)
    info = np.iinfo(dtype)
    if arr.null_count:
        row = int(np.flatnonzero(arr.is_null().to_numpy(zero_copy_only=False))[0])
        raise FormatError(f"empty value on line {f.line(row)}", path=f.path, field=name)
    t = arr.type
    if pa.types.is_integer(t):
        v = arr.to_numpy()
    elif pa.types.is_floating(t):
        x = arr.to_numpy()
        bad = ~np.isfinite(x) | (x != np.round(x))
        if bad.any():
            row = int(np.flatnonzero(bad)[0])
            raise FormatError(
                f"expected integer ADC counts, got {_text(x[row])} on line {f.line(row)}",
                path=f.path,
                field=name,
            )
        out = (x < info.min) | (x > info.max)
        if out.any():
            row = int(np.flatnonzero(out)[0])
            raise FormatError(
                f"value {_text(x[row])} on line {f.line(row)} does not fit "
                f"{np.dtype(dtype).name} ({info.min}..{info.max})",
                path=f.path,
                field=name,
            )
        v = x.astype(np.int64)
    else:
        raise _not_number(f, col, "a number")
    if v.size and (v.min() < info.min or v.max() > info.max):
        row = int(np.flatnonzero((v < info.min) | (v > info.max))[0])
        raise FormatError(
            f"value {v[row]} on line {f.line(row)} does not fit {np.dtype(dtype).name} "
            f"({info.min}..{info.max})",
            path=f.path,
            field=name,
        )
    return v.astype(dtype)


def floats(f: CsvFile, col: int) -> np.ndarray:
    """Column ``col`` as float64 (displacements, efforts); decimal commas accepted off ``,``."""
    name, arr = f.header[col], f.table.column(col)
    if arr.null_count:
        row = int(np.flatnonzero(arr.is_null().to_numpy(zero_copy_only=False))[0])
        raise FormatError(f"empty value on line {f.line(row)}", path=f.path, field=name)
    if pa.types.is_integer(arr.type) or pa.types.is_floating(arr.type):
        return arr.to_numpy().astype(np.float64)
    if f.delimiter != "," and pa.types.is_string(arr.type):
        try:
            return pc.cast(pc.replace_substring(arr, ",", "."), pa.float64()).to_numpy()
        except pa.ArrowInvalid:
            pass
    raise _not_number(f, col, "a number")


def _not_number(f: CsvFile, col: int, what: str) -> FormatError:
    vals = f.table.column(col).to_pylist()
    row = next((i for i, v in enumerate(vals) if not _is_number(str(v))), 0)
    return FormatError(
        f"expected {what} on line {f.line(row)}, got {vals[row]!r}",
        path=f.path,
        field=f.header[col],
    )


def _text(x: float) -> str:
    return repr(float(x)) if np.isfinite(x) else str(x)


def times_ns(f: CsvFile, col: int, unit: str) -> np.ndarray:
    """Column ``col`` as integer ns, exactly: integers and decimals of any length without a
    float in between (rounded half-even past 1 ns), or ISO 8601 date-times."""
    name = f.header[col]
    arr = f.table.column(col)
    if arr.null_count:
        row = int(np.flatnonzero(arr.is_null().to_numpy(zero_copy_only=False))[0])
        raise FormatError(f"empty time on line {f.line(row)}", path=f.path, field=name)
    scale = TIME_UNITS[unit]
    if pa.types.is_integer(arr.type):
        v = arr.to_numpy()
        if v.size and np.abs(v).max() > _MAX_NS // scale:
            return _times_slow(f, col, [str(x) for x in v.tolist()], scale)
        return v.astype(np.int64) * scale
    if pa.types.is_timestamp(arr.type):
        return pc.cast(arr, pa.timestamp("ns")).cast(pa.int64()).to_numpy()
    if pa.types.is_string(arr.type):
        t = _times_decimal(arr, scale)
        if t is not None:
            return t
    return _times_slow(f, col, [str(x) for x in arr.to_pylist()], scale)


def _times_decimal(arr: pa.ChunkedArray, scale: int) -> np.ndarray | None:
    """Exact parse of plain decimals ``[-]digits[.digits]`` in C (pyarrow compute): drop the
    point, read the integer, scale by the missing decimals. None if any value is not one."""
    digits = len(str(scale)) - 1
    s = pc.utf8_trim_whitespace(arr)
    point = pc.find_substring(s, ".").to_numpy()
    frac = np.where(point >= 0, pc.utf8_length(s).to_numpy() - point - 1, 0)
    if frac.size and frac.max() > digits:
        return None  # rounding below 1 ns: the slow path does it with decimals
    try:
        v = pc.cast(pc.replace_substring(s, ".", "", max_replacements=1), pa.int64()).to_numpy()
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        return None
    mult = np.power(10, digits - frac).astype(np.int64)
    if v.size and (np.abs(v) > _MAX_NS // mult).any():
        return None  # out of range: the slow path says so
    return v * mult


def _times_slow(f: CsvFile, col: int, text: list[str], scale: int) -> np.ndarray:
    out = np.empty(len(text), np.int64)
    for i, s in enumerate(text):
        raw = s.strip()
        try:
            d = Decimal(raw.replace(",", ".") if f.delimiter != "," else raw)
        except InvalidOperation:
            d = None
        if d is None or not d.is_finite():
            iso = _iso_ns(text)
            if iso is not None:
                return iso
            raise FormatError(
                f"expected a time on line {f.line(i)}, got {raw!r}",
                path=f.path,
                field=f.header[col],
            )
        ns = int((d * scale).to_integral_value())
        if abs(ns) > _MAX_NS:
            raise FormatError(
                f"time {raw} on line {f.line(i)} is out of range (64-bit nanoseconds reach "
                "year 2262)",
                path=f.path,
                field=f.header[col],
            )
        out[i] = ns
    return out


def _iso_ns(text: list[str]) -> np.ndarray | None:
    try:
        ts = pc.cast(pa.array([s.strip() for s in text]), pa.timestamp("ns"))
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        return None
    return ts.cast(pa.int64()).to_numpy()
