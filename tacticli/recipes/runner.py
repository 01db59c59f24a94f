"""Running a validated recipe: steps in order, the cache, the report files."""

from __future__ import annotations

import json
import pickle
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from tacticli import __version__
from tacticli.fileio import write_atomic
from tacticli.recipes.cache import step_key
from tacticli.recipes.spec import STEP_KINDS, Recipe, RunContext
from tacticli.tables import format_table


@dataclass
class StepRecord:
    id: str
    kind: str
    params: dict[str, Any]
    cached: bool
    seconds: float
    summary: dict[str, Any]
    files: list[str]


def plan(recipe: Recipe) -> list[dict[str, Any]]:
    """What ``--dry-run`` shows: each step with its resolved options."""
    rows = []
    for s in recipe.steps:
        opts = STEP_KINDS[s.kind].options_for(s.params)
        resolved = {k: s.params.get(k, o.default) for k, o in opts.items()}
        rows.append(
            {
                "step": s.id,
                "command": s.kind,
                "options": ", ".join(
                    f"{k}={v}" for k, v in resolved.items() if v is not None and v != []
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
) -> dict[str, Any]:
    """Run every step in order; returns the report (also written as report.json/report.md)."""
    recipe.output.mkdir(parents=True, exist_ok=True)
    (recipe.output / "recipe.yaml").write_text(recipe.text, encoding="utf-8")
    ctx = RunContext(recipe=recipe, sink=sink, echo=echo)
    cache = recipe.output / ".cache"
    cache.mkdir(exist_ok=True)
    records: list[StepRecord] = []
    for s in recipe.steps:
        key = step_key(ctx, s)
        ctx.keys[s.id] = key
        cfile = cache / f"{s.id}-{key}.pkl"
        start = time.perf_counter()
        ctx.files = []
        cached = False
        if use_cache and cfile.exists():
            try:
                with open(cfile, "rb") as fh:
                    result, summary, files = pickle.load(fh)
                cached = all(Path(f).exists() for f in files)
            except (OSError, pickle.UnpicklingError, EOFError, AttributeError, ImportError):
                cached = False
        if not cached:
            result = STEP_KINDS[s.kind].run(ctx, s)
            summary = summarize_result(result)
            files = list(ctx.files)
            entry = (result, summary, files)
            write_atomic(
                cfile,
                lambda fh, e=entry: pickle.dump(e, fh, protocol=pickle.HIGHEST_PROTOCOL),
                binary=True,
            )
        ctx.results[s.id] = result
        kind = STEP_KINDS[s.kind]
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
            f"{s.id:<12} {'cached' if cached else 'done':<7} {rec.seconds:7.2f} s  "
            + ", ".join(
                f"{k}={v}"
                for k, v in summary.items()
                if isinstance(v, str | int | float) and not isinstance(v, bool)
            )
        )
    report = {
        "recipe": recipe.path,
        "name": recipe.name,
        "recipe_hash": recipe.hash,
        "tacticli_version": __version__,
        "output": str(recipe.output),
        "rrd": str(recipe.output / recipe.rrd) if recipe.rrd else None,
        "steps": [r.__dict__ for r in records],
    }
    _write_report(recipe, report)
    return report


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
    (recipe.output / "report.json").write_text(json.dumps(report, indent=2), encoding="utf-8")
    lines = [
        f"# {recipe.name}",
        "",
        f"recipe `{recipe.path}` (hash {recipe.hash}), tacticli {__version__}",
        "",
    ]
    if report.get("rrd"):
        lines += [
            f"Rerun recording: `{report['rrd']}` (open with `tacticli view {report['rrd']}`)",
            "",
        ]
    lines += ["## Steps", "", "```"]
    lines.append(
        format_table(
            [
                {
                    "step": r["id"],
                    "command": r["kind"],
                    "cached": r["cached"],
                    "seconds": r["seconds"],
                }
                for r in report["steps"]
            ]
        )
    )
    lines.append("```")
    for r in report["steps"]:
        tables = r["summary"].get("tables") if isinstance(r["summary"], dict) else None
        if not tables:
            continue
        for title, rows in tables.items():
            lines += ["", f"## {r['id']}: {title}", "", "```", format_table(rows), "```"]
    (recipe.output / "report.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
