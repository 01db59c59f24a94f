"""Running a validated recipe: steps in order, the cache, the lock, the report files."""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tacticli
from tacticli.errors import RecipeError
from tacticli.fileio import output_error, write_atomic
from tacticli.recipes import cache
from tacticli.recipes.cache import step_key
from tacticli.recipes.spec import (
    CACHE_DIR,
    LOCK_FILE,
    STEP_KINDS,
    Progress,
    Recipe,
    RunContext,
    no_progress,
)


@dataclass
class StepRecord:
    id: str
    kind: str
    params: dict[str, Any]
    cached: bool
    seconds: float
    summary: dict[str, Any]
    files: list[str]


def plan(recipe: Recipe, use_cache: bool = True) -> list[dict[str, Any]]:
    """What ``--dry-run`` shows: each step, whether the cache would serve it, its options."""
    ctx = RunContext(recipe=recipe)
    cache_dir = recipe.output / CACHE_DIR
    rows = []
    for s in recipe.steps:
        key = ctx.keys[s.id] = step_key(ctx, s)
        if not STEP_KINDS[s.kind].cache:
            why = "never cached"
        else:
            why = cache.probe(recipe.output, cache_dir, s, key) if use_cache else "--no-cache"
        opts = STEP_KINDS[s.kind].options_for(s.params)
        resolved = {k: s.params.get(k, o.default) for k, o in opts.items()}
        rows.append(
            {
                "step": s.id,
                "command": s.kind,
                "would": "use cache" if not why else f"run ({why})",
                "options": ", ".join(
                    f"{k}={','.join(map(str, v)) if isinstance(v, list) else v}"
                    for k, v in resolved.items()
                    if v is not None and v != []
                ),
            }
        )
    return rows


def run_recipe(
    recipe: Recipe,
    *,
    use_cache: bool = True,
    sink: Any = None,
    echo: Callable[[str], None] = print,
    progress: Progress | None = None,
    lock: bool = True,
) -> dict[str, Any]:
    """Run every step in order; returns the report (also written as report.json/report.md).

    ``echo`` gets one line per step as it starts (``running``) and ends (``done`` or
    ``cached``, with seconds); ``progress(length, label)`` is the caller's progress bar for the
    steps that have one (a context manager whose value has ``update(n)``). ``lock=False``: the
    caller already holds :func:`folder_lock` (to open the recording under it).
    """
    out = recipe.output
    with output_folder(out) if lock else contextlib.nullcontext():
        write_atomic(out / "recipe.yaml", lambda fh: fh.write(recipe.text), binary=False)
        ctx = RunContext(recipe=recipe, sink=sink, echo=echo, progress=progress or no_progress)
        cache_dir = out / CACHE_DIR
        cache_dir.mkdir(exist_ok=True)
        records: list[StepRecord] = []
        width = max(len(s.id) for s in recipe.steps)
        for s in recipe.steps:
            key = step_key(ctx, s)
            ctx.keys[s.id] = key
            start = time.perf_counter()
            ctx.files = []
            kind = STEP_KINDS[s.kind]
            if not kind.cache:
                hit, why = None, "never cached"
            elif use_cache:
                hit, why = cache.load(out, cache_dir, s, key)
            else:
                hit, why = None, "--no-cache"
            cached = hit is not None
            if hit is not None:
                result, summary, files = hit.result, hit.summary, hit.files
            else:
                echo(f"{s.id:<{width}}  running  {s.kind} ({why})")
                result = STEP_KINDS[s.kind].run(ctx, s)
                summary = summarize_result(result)
                files = list(dict.fromkeys(ctx.files))
                problem = kind.cache and cache.save(out, cache_dir, s, key, result, summary, files)
                if problem:
                    echo(f"{s.id:<{width}}  {problem}")
            ctx.results[s.id] = result
            if sink is not None and kind.log is not None:
                kind.log(ctx, s, result)
            rec = StepRecord(
                id=s.id,
                kind=s.kind,
                params=dict(s.params),
                cached=cached,
                seconds=round(time.perf_counter() - start, 3),
                summary=summary,
                files=files,
            )
            records.append(rec)
            echo(
                f"{s.id:<{width}}  {'cached' if cached else 'done':<7}  {rec.seconds:7.2f} s  "
                + _brief(summary)
            )
        report = {
            "recipe": recipe.path,
            "name": recipe.name,
            "recipe_hash": recipe.hash,
            "tacticli_version": tacticli.__version__,
            "output": str(out),
            "rrd": str(out / recipe.rrd) if recipe.rrd else None,
            "steps": [r.__dict__ for r in records],
        }
        _write_report(recipe, report)
    return report


def _brief(summary: Any) -> str:
    if not isinstance(summary, dict):
        return ""
    return ", ".join(
        f"{k}={v}"
        for k, v in summary.items()
        if isinstance(v, str | int | float) and not isinstance(v, bool)
    )


@contextlib.contextmanager
def output_folder(folder: Path) -> Iterator[None]:
    """Make ``folder`` (and its missing parents) and hold its lock for one run.

    A run that fails having made the folder, and having put nothing in it but its own copy of
    the recipe, its lock and an empty cache (a full disk at the first write, a bad input at the
    first step, Ctrl-C), takes those and the folders it made away again: no debris is left,
    and nothing recorded is lost, since nothing was recorded. Anything else in it (a step's
    output, a cached result, a recording) keeps the whole folder as it is.
    """
    made = [p for p in (folder, *folder.parents) if not p.exists()]  # innermost first
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise output_error(exc, folder) from exc
    with folder_lock(folder, made=made):
        yield


def _remove_if_bare(folder: Path, made: list[Path]) -> None:
    """Remove the bookkeeping of a run that recorded nothing, then the folders it made."""
    bare = {"recipe.yaml", LOCK_FILE, CACHE_DIR}
    inside = list(folder.iterdir())
    if any(p.name not in bare for p in inside) or any((folder / CACHE_DIR).glob("*")):
        return
    with contextlib.suppress(OSError):
        for p in inside:
            if p.is_dir():
                p.rmdir()
            else:
                p.unlink()
        for p in made:  # innermost first; a folder someone else filled meanwhile stays
            p.rmdir()


@contextlib.contextmanager
def folder_lock(folder: Path, *, made: list[Path] | None = None) -> Iterator[None]:
    """Hold ``<folder>/.lock`` for one run; a second run on the folder fails at once, clearly.

    The lock is the kernel's (``flock``): it goes with the process, so a killed run leaves
    nothing stale behind. ``made``: the folders this run made (:func:`output_folder`); a run
    that fails recording nothing removes them, under the lock.
    """
    path = folder / LOCK_FILE
    try:
        fh = open(path, "a+", encoding="utf-8")  # noqa: SIM115 - held for the whole run
    except OSError as exc:
        if made:
            _remove_if_bare(folder, made)
        raise output_error(exc, path) from exc
    try:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip() or "another process"
            raise RecipeError(
                f"{folder}: another `tacticli run` is using this output folder ({holder}); "
                "wait for it to finish or give another folder with -o"
            ) from None
        try:
            fh.seek(0)
            fh.truncate()
            fh.write(f"pid {os.getpid()}\n")
            fh.flush()
        except OSError as exc:  # a full disk: one line naming the lock file
            raise output_error(exc, path) from exc
        yield
    except BaseException:
        if made:
            _remove_if_bare(folder, made)
        raise
    finally:
        with contextlib.suppress(OSError):  # the pid line that did not fit: nothing to keep
            fh.close()


def summarize_result(result: Any) -> dict[str, Any]:
    """A step result's JSON-safe summary for the report (its ``summary()`` if it has one)."""
    if hasattr(result, "summary") and callable(result.summary):
        return _json_safe(result.summary())
    if isinstance(result, dict):
        return _json_safe({k: v for k, v in result.items() if not k.startswith("_")})
    if isinstance(result, list):
        return {"items": len(result)}
    return {}


def _json_safe(obj: Any) -> Any:
    return json.loads(json.dumps(obj, default=lambda o: getattr(o, "tolist", lambda: str(o))()))


def _write_report(recipe: Recipe, report: dict[str, Any]) -> None:
    out = recipe.output
    write_atomic(out / "report.json", lambda fh: json.dump(report, fh, indent=2), binary=False)
    lines = [
        f"# {recipe.name}",
        "",
        f"Recipe `{recipe.path}` (hash `{recipe.hash}`), tacticli {report['tacticli_version']}.",
        "",
    ]
    if report.get("rrd"):
        lines += [
            f"Rerun recording: `{report['rrd']}` (open with `tacticli view {report['rrd']}`).",
            "",
        ]
    lines += ["## Steps", ""]
    lines += markdown_table(
        [
            {
                "step": r["id"],
                "command": r["kind"],
                "state": "cached" if r["cached"] else "ran",
                "seconds": r["seconds"],
                "files": ", ".join(f"`{f}`" for f in r["files"]),
            }
            for r in report["steps"]
        ]
    )
    for r in report["steps"]:
        tables = r["summary"].get("tables") if isinstance(r["summary"], dict) else None
        for title, rows in (tables or {}).items():
            lines += ["", f"## {r['id']}: {title}", ""]
            lines += markdown_table(display_rows(rows))
    text = "\n".join(lines) + "\n"
    write_atomic(out / "report.md", lambda fh: fh.write(text), binary=False)


# the CLI's column names for the summary fields of the replays (tacticli replay coopt|identify)
_COLUMN = {
    "found_best": "found best",
    "found_rate": "found",
    "final_best": "final best",
    "final_accuracy": "best accuracy",
    "wrong_confident": "wrong >= threshold",
    "b_hat": "B̂",
    "b_biased": "B̂ biased",
}


def display_rows(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Rows as the CLI shows them: each ``x``/``x_lo``/``x_hi`` triple (or ``value``/``lo``/
    ``hi``) becomes one ``x [95% CI]`` column reading ``x [lo, hi]``; names as the CLI's."""
    out = []
    for row in rows:
        shown: dict[str, Any] = {}
        for k, v in row.items():
            if k.endswith(("_lo", "_hi")) or k in ("lo", "hi"):
                continue
            stem = k[: -len("_best")] if k.endswith("_best") else k
            lo, hi = (f"{stem}_lo", f"{stem}_hi") if k != "value" else ("lo", "hi")
            name = _COLUMN.get(k, k.replace("_", " "))
            if lo in row and hi in row:
                shown[f"{name} [95% CI]"] = f"{_cell(v)} [{_cell(row[lo])}, {_cell(row[hi])}]"
            else:
                shown[name] = v
        out.append(shown)
    return out


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return "" if v != v else f"{v:.4g}"
    if isinstance(v, list | tuple):
        return ", ".join(_cell(x) for x in v)
    return str(v).replace("|", "\\|").replace("\n", " ")


def markdown_table(rows: list[dict[str, Any]]) -> list[str]:
    """Rows as a GitHub-flavoured Markdown table (numbers right-aligned, no ``None``)."""
    if not rows:
        return ["(no rows)"]
    cols = list(dict.fromkeys(k for r in rows for k in r))
    numeric = [
        all(
            isinstance(r.get(c), int | float) and not isinstance(r.get(c), bool)
            for r in rows
            if r.get(c) is not None
        )
        for c in cols
    ]
    lines = ["| " + " | ".join(cols) + " |"]
    lines.append("| " + " | ".join("---:" if n else "---" for n in numeric) + " |")
    for r in rows:
        lines.append("| " + " | ".join(_cell(r.get(c)) for c in cols) + " |")
    return lines
