"""YAML recipes: a whole study in one file (issue 7).

A recipe names its steps after CLI commands, with the CLI's option names::

    name: quickstart
    output: out/quickstart            # one folder for everything the recipe writes
    rrd: quickstart.rrd               # optional: every step logs into this recording
    steps:
      - acquire: {rig: cyskin, repeats: 3, seed: 0}
      - encode: {method: pca, input: acquire, components: 2}
      - fit: {input: encode, task: texture}
      - rank: {input: fit}

A step's ``id`` defaults to its command name (``acquire``); ``input`` names an earlier step (results
pass in memory) or a file. Everything is validated before anything runs, with file:line:column
marks; ``--set step.option=value`` overrides; a step whose inputs, parameters and code version are
unchanged is served from the output folder's cache.

Layout (imports go one way, top to bottom): ``spec`` (option specs, step kinds, parsed recipes,
the run context), ``steps`` (the step kinds, calling the CLI's library functions), ``loader``
(parse and validate), ``cache`` (step keys and cache entries), ``runner`` (run and report).
"""

from __future__ import annotations

from tacticli.recipes.cache import step_key
from tacticli.recipes.loader import load_recipe
from tacticli.recipes.runner import StepRecord, plan, run_recipe, summarize_result
from tacticli.recipes.spec import (
    STEP_KINDS,
    Mark,
    Option,
    Recipe,
    RunContext,
    Step,
    StepKind,
    resolve_path,
    step_kind,
)
from tacticli.recipes.steps import step_names

__all__ = [
    "STEP_KINDS",
    "Mark",
    "Option",
    "Recipe",
    "RunContext",
    "Step",
    "StepKind",
    "StepRecord",
    "load_recipe",
    "plan",
    "resolve_path",
    "run_recipe",
    "step_key",
    "step_kind",
    "step_names",
    "summarize_result",
]
