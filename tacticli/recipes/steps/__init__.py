"""Recipe step kinds, named after CLI commands and calling the same library functions.

Each step returns an in-memory result (trials, a features table, beliefs, a ranking, an
evaluation, replay results) that later steps take by step id, and writes the files it is asked
to write (``output:``) into the recipe's output folder.
"""

from __future__ import annotations

# the step kinds register as their modules load: acquire, import, encode, fit, rank, classify,
# evaluate, replay, explore, view, in this order (as before the split)
# isort: off
import tacticli.recipes.steps.data
import tacticli.recipes.steps.beliefs
import tacticli.recipes.steps.evaluate
import tacticli.recipes.steps.replay
import tacticli.recipes.steps.explore  # noqa: F401
# isort: on

from tacticli.recipes.steps.beliefs import (  # noqa: F401
    _beliefs_of,
    _log_fit,
    _run_classify,
    _run_fit,
    _run_rank,
)
from tacticli.recipes.steps.common import (  # noqa: F401
    _COMMON,
    _counted,
    _logger,
    _name,
    _out,
    _table_of,
    _tasks,
    _trials_of,
    _write_json,
    step_names,
)
from tacticli.recipes.steps.data import (  # noqa: F401
    _BASELINE,
    _ENCODE_OPTIONS,
    _LENGTH,
    _run_acquire,
    _run_encode,
    _run_import,
)
from tacticli.recipes.steps.evaluate import (  # noqa: F401
    _run_evaluate,
)
from tacticli.recipes.steps.explore import (  # noqa: F401
    _log_explore,
    _run_explore,
    _run_view,
)
from tacticli.recipes.steps.replay import (  # noqa: F401
    _POLICIES,
    _identify_folds,
    _log_replay,
    _opt_str,
    _run_replay,
    _session,
)
from tacticli.recipes.steps.results import (  # noqa: F401
    Beliefs,
    Classification,
    Evaluations,
    Exploration,
    Ranking,
    Replays,
    Table,
    Trials,
    _calibration_cells,
    _reliability_rows,
    _round_row,
)

__all__ = [
    "Beliefs",
    "Classification",
    "Evaluations",
    "Exploration",
    "Ranking",
    "Replays",
    "Table",
    "Trials",
    "step_names",
]
