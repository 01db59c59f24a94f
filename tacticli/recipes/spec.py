"""The recipe language's data: option specs, step kinds and their registry, parsed steps and
recipes, and the context a running step sees. Imports nothing else of tacticli.recipes."""

from __future__ import annotations

import contextlib
import os
import re
from collections.abc import Callable, Iterator, Mapping
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Any, Protocol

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
    writes: bool = False  # a file the step writes: must stay inside the output folder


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
    cache: bool = True  # False: always run (cheap steps whose result names this very folder)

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


_ID = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")
# files of the output folder that tacticli itself writes; a step may not overwrite them
CACHE_DIR = ".cache"
LOCK_FILE = ".lock"
RESERVED = ("recipe.yaml", "report.json", "report.md", CACHE_DIR, LOCK_FILE)


def id_problem(sid: str) -> str | None:
    if _ID.fullmatch(sid) and sid not in (".", ".."):
        return None
    return f"expected a name (letters, digits, '_', '-', '.'; at most 64; not a path), got {sid!r}"


def _climbs(value: str) -> str | None:
    pure = PurePosixPath(value.replace("\\", "/"))
    if pure.is_absolute() or PureWindowsPath(value).drive or value.startswith("~"):
        return "an absolute path"
    if ".." in pure.parts:
        return "a path that climbs out with '..'"
    return None


def output_problem(value: str) -> str | None:
    """Why ``value`` is not a file name inside the output folder (None if it is)."""
    how = _climbs(value)
    if how:
        return f"expected a file inside the output folder, got {how}: {value!r}"
    parts = PurePosixPath(value.replace("\\", "/")).parts
    if not parts:
        return f"expected a file name, got {value!r}"
    if parts[0] in RESERVED:
        return f"{parts[0]!r} is written by tacticli itself; choose another name"
    return None


def inside(folder: Path, name: str) -> Path:
    """``folder / name``, or a RecipeError if that resolves (links followed) outside ``folder``."""
    root = folder.resolve()
    p = folder / name
    real = p.resolve()
    if real != root and not real.is_relative_to(root):
        raise RecipeError(f"{p}: resolves to {real}, outside the output folder {root}")
    return p


class Bar(Protocol):
    def update(self, n: int) -> Any: ...


# ``progress(length, label)``: a context manager whose value has ``update(n)``; the CLI passes
# click's bar, the library never imports click
Progress = Callable[[int | None, str], AbstractContextManager[Bar]]


class _NoBar:
    def update(self, n: int) -> None:
        pass


@contextlib.contextmanager
def no_progress(length: int | None, label: str) -> Iterator[Bar]:
    yield _NoBar()


@dataclass
class RunContext:
    """What a step sees: the recipe, earlier results, the output folder and the shared sink."""

    recipe: Recipe
    results: dict[str, Any] = field(default_factory=dict)
    keys: dict[str, str] = field(default_factory=dict)
    sink: Any = None
    files: list[str] = field(default_factory=list)
    echo: Callable[[str], None] = print
    progress: Progress = no_progress

    def input(self, step: Step, name: str = "input") -> Any:
        """An earlier step's result, or a path resolved against the recipe's folder."""
        value = step.params.get(name)
        if value is None:
            raise RecipeError(f"{step.mark}: {step.id}.{name}: missing required option")
        if value in self.results:
            return self.results[value]
        return resolve_path(str(value), Path(self.recipe.path).parent)

    def out(self, name: str) -> Path:
        """A file in the output folder (recorded, relative to it, in the cache and report).

        The loader already refused absolute names and ``..``; this also refuses a name that a
        symbolic link inside the folder would carry outside it.
        """
        p = inside(self.recipe.output, name)
        p.parent.mkdir(parents=True, exist_ok=True)
        inside(self.recipe.output, name)  # a folder made above could not have moved it, but check
        self.files.append(name)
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
