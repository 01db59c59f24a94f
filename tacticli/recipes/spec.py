"""The recipe language's data: option specs, step kinds and their registry, parsed steps and
recipes, and the context a running step sees. Imports nothing else of tacticli.recipes."""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tacticli.errors import RecipeError

# ---------------------------------------------------------------------------------------- specs


@dataclass(frozen=True)
class Option:
    """One step option: its type (``int``, ``float``, ``str``, ``bool``, ``list[str]``, ``path``,
    ``step``, ``step|path``, ``mapping``), default, and constraints."""

    type: str
    default: Any = None
    required: bool = False
    choices: tuple[Any, ...] | None = None
    min: float | None = None
    max: float | None = None
    help: str = ""
    pattern: str | None = None  # a str (or int) option's whole value must match this regex


@dataclass(frozen=True)
class StepKind:
    """A step kind named after a CLI command; ``run(ctx, step)`` returns the step's result."""

    name: str
    options: Mapping[str, Option]
    run: Callable[[RunContext, Step], Any]
    help: str = ""
    # logs a (possibly cached) result into the recipe's recording: ``log(ctx, step, result)``
    log: Callable[[RunContext, Step, Any], None] | None = None
    # a choice option whose value selects extra options, e.g. encode.method -> pca/biotac
    variants: Mapping[str, Mapping[str, Mapping[str, Option]]] = field(default_factory=dict)

    def options_for(self, params: Mapping[str, Any]) -> dict[str, Option]:
        opts = dict(self.options)
        for key, table in self.variants.items():
            extra = table.get(str(params.get(key, self.options[key].default)), {})
            opts.update(extra)
        return opts


STEP_KINDS: dict[str, StepKind] = {}


def step_kind(kind: StepKind) -> StepKind:
    STEP_KINDS[kind.name] = kind
    return kind


@dataclass(frozen=True)
class Mark:
    file: str
    line: int
    column: int

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.column}"


@dataclass(frozen=True)
class Step:
    id: str
    kind: str
    params: Mapping[str, Any]
    mark: Mark
    marks: Mapping[str, Mark] = field(default_factory=dict)
    index: int = 0  # position in the recipe's list of steps


@dataclass(frozen=True)
class Recipe:
    path: str
    name: str
    output: Path
    rrd: str | None
    steps: tuple[Step, ...]
    hash: str
    text: str


def resolve_path(value: str, base: Path) -> Path:
    """Paths in a recipe are relative to the current folder, then to the recipe's folder;
    ``$TACTICLI_SHARED``-style variables and ``~`` expand."""
    from tacticli.paths import shared_dir

    expanded = os.path.expanduser(value.replace("${shared}", str(shared_dir())))
    expanded = os.path.expandvars(expanded)
    cand = Path(expanded)
    if cand.is_absolute() or cand.exists():
        return cand
    return base / cand


@dataclass
class RunContext:
    """What a step sees: the recipe, earlier results, the output folder and the shared sink."""

    recipe: Recipe
    results: dict[str, Any] = field(default_factory=dict)
    keys: dict[str, str] = field(default_factory=dict)
    sink: Any = None
    files: list[str] = field(default_factory=list)
    echo: Callable[[str], None] = print

    def input(self, step: Step, name: str = "input") -> Any:
        """An earlier step's result, or a path resolved against the recipe's folder."""
        value = step.params.get(name)
        if value is None:
            raise RecipeError(f"{step.mark}: {step.id}.{name}: missing required option")
        if value in self.results:
            return self.results[value]
        return resolve_path(str(value), Path(self.recipe.path).parent)

    def out(self, name: str) -> Path:
        """A file in the output folder (recorded in the report)."""
        p = self.recipe.output / name
        p.parent.mkdir(parents=True, exist_ok=True)
        self.files.append(str(p))
        return p

    def params(self, step: Step) -> dict[str, Any]:
        """Every option of the step, defaults filled in."""
        opts = STEP_KINDS[step.kind].options_for(step.params)
        return {k: self.param(step, k) for k in opts}

    def param(self, step: Step, name: str) -> Any:
        kind = STEP_KINDS[step.kind]
        opts = kind.options_for(step.params)
        value = step.params.get(name)
        return opts[name].default if value is None else value
