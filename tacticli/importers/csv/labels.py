"""Labels from a CSV file's path: ``--labels`` patterns (``{object}/{trial:d}.csv``), a regex with
named groups (``--labels-regex``) or a mapping file (``--labels-csv``)."""

from __future__ import annotations

import csv as stdcsv
import os
import re
from collections.abc import Mapping
from pathlib import Path

from tacticli.errors import FormatError, InputError

SPECIAL = ("object", "movement", "morphology", "session", "trial")


_PLACEHOLDER = re.compile(r"(\{[A-Za-z_][A-Za-z0-9_]*(?::[da])?\}|\*)")
_KIND = {"": "[^/]+", "d": "[0-9]+", "a": "[A-Za-z]+"}


def label_regex(pattern: str) -> re.Pattern[str]:
    """``{object}/{object}_{trial}_bio.csv`` -> a regex matching the end of a path.

    ``{name}`` matches within one folder level (as much as it can), ``{name:d}`` digits only,
    ``{name:a}`` letters only; a ``{name}`` directly followed by another field matches as little
    as it can, so ``{object}{trial:d}.csv`` reads ``mug12.csv`` as object ``mug``, trial ``12``.
    """
    out, seen = [], set()
    toks = [t for t in _PLACEHOLDER.split(pattern.replace(os.sep, "/")) if t]
    for i, tok in enumerate(toks):
        if tok == "*":
            out.append("[^/]*")
        elif _PLACEHOLDER.fullmatch(tok):
            name, _, kind = tok[1:-1].partition(":")
            nxt = toks[i + 1] if i + 1 < len(toks) else ""
            body = _KIND[kind]
            if not kind and nxt.startswith("{"):
                body += "?"
            out.append(f"(?P={name})" if name in seen else f"(?P<{name}>{body})")
            seen.add(name)
        else:
            if "{" in tok or "}" in tok:
                raise InputError(
                    f"bad field in the labels pattern near {tok!r}: use {{name}}, {{name:d}} "
                    "(digits) or {name:a} (letters)",
                    field="--labels",
                )
            out.append(re.escape(tok))
    return re.compile("(?:^|/)" + "".join(out) + "$")


def user_regex(text: str) -> re.Pattern[str]:
    """``--labels-regex``: a Python regex whose named groups are labels, searched in the path."""
    try:
        rx = re.compile(text)
    except re.error as exc:
        raise InputError(f"not a regular expression ({exc})", field="--labels-regex") from exc
    if not rx.groupindex:
        raise InputError(
            "the regex names no group; write e.g. '(?P<object>[a-z]+)(?P<trial>[0-9]+)[.]csv$'",
            field="--labels-regex",
        )
    return rx


def path_labels(
    path: str | os.PathLike[str], regex: re.Pattern[str], pattern: str, option: str = "--labels"
) -> dict[str, str]:
    m = regex.search(Path(path).as_posix())
    if m is None:
        raise FormatError(
            f"path does not match the labels pattern {pattern!r}", path=path, field=option
        )
    return {k: v for k, v in m.groupdict().items() if v is not None}


def read_labels_csv(path: str | os.PathLike[str]) -> dict[str, dict[str, str]]:
    """``--labels-csv``: a mapping file with a ``file`` column (a path relative to the mapping
    file's folder, or a bare file name) and one column per label."""
    p = Path(path)
    if not p.is_file():
        raise InputError("no such file", path=p, field="--labels-csv")
    try:
        with open(p, newline="", encoding="utf-8-sig") as fh:
            rows = list(stdcsv.reader(fh))
    except (UnicodeDecodeError, stdcsv.Error) as exc:
        raise FormatError(
            f"not a readable UTF-8 CSV ({exc})", path=p, field="--labels-csv"
        ) from exc
    if not rows:
        raise FormatError("empty file (expected a header with a 'file' column)", path=p)
    header = [h.strip() for h in rows[0]]
    body = [r for r in rows[1:] if any(c.strip() for c in r)]
    for n, r in enumerate(body):
        if len(r) != len(header):
            raise FormatError(
                f"line {n + 2} has {len(r)} values, the header has {len(header)}", path=p
            )
    cols = {h: [r[k] for r in body] for k, h in enumerate(header)}
    if "file" not in cols:
        raise FormatError("expected a 'file' column naming each CSV", path=p, field="file")
    out: dict[str, dict[str, str]] = {}
    for i, f in enumerate(cols["file"]):
        key = f.strip().replace(os.sep, "/")
        if not key:
            raise FormatError(f"line {i + 2}: empty file name", path=p, field="file")
        if key in out:
            raise FormatError(f"line {i + 2}: {key} is listed twice", path=p, field="file")
        out[key] = {k: v[i].strip() for k, v in cols.items() if k != "file" and v[i].strip()}
    return out


def mapped_labels(
    path: Path, table: Mapping[str, dict[str, str]], base: Path, source: str
) -> dict[str, str]:
    """The ``--labels-csv`` row of ``path``: by its path relative to the mapping file's
    folder, else by its file name."""
    try:
        rel = path.resolve().relative_to(base.resolve()).as_posix()
    except ValueError:
        rel = None
    for key in (rel, path.name):
        if key is not None and key in table:
            return dict(table[key])
    raise FormatError(f"{path.name} is not listed in the labels file", path=source, field="file")
