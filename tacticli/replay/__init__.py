"""Offline exploration replays on recorded trials (DESIGN §6): Scimeca's co-optimisation and
Xu's identification. Pure: a :class:`~tacticli.features.FeatureTable` and seeds in, records out.

- :mod:`tacticli.replay.coopt` — Scimeca's co-optimisation (:func:`replay_coopt`);
- :mod:`tacticli.replay.cooptimiser` — one co-optimisation as it runs (the replay's, the live
  loop's and the audit's :class:`~tacticli.replay.cooptimiser.Cooptimiser`);
- :mod:`tacticli.replay.trajectories` — every pair's accuracy and B̂ at every depth of one
  seed's draws, computed for all pairs at once and shared by the policies (what makes the
  replay fast; the same numbers as the step-by-step :class:`Cooptimiser`);
- :mod:`tacticli.replay.identify` — Xu's identification (:func:`replay_identify`);
- :mod:`tacticli.replay.folds` — identification by k-fold when there is one session
  (:func:`replay_identify_folds`);
- :mod:`tacticli.replay.statistics` — interval estimates and calibration metrics;
- :mod:`tacticli.replay.common` — runners, seeds, JSON output.

Each submodule's docstring states its protocol exactly.

Seeds: run ``i`` of every policy uses child ``i`` of ``SeedSequence(seed).spawn(n_seeds)``, and
within it the trial draws and the policy's own randomness have separate child streams, so every
policy sees the same draws for the same seed (common random numbers: the ratios are paired).
A run depends only on its seed, so results are identical whatever runs them
(:mod:`tacticli.parallel` fans runs out to processes or a Dask cluster via ``runner``).

Intervals: 95 % percentile bootstrap of the mean over seeds (``scipy.stats.bootstrap``, 9999
resamples, fixed seed); ratios of means use the paired bootstrap over seeds.
"""

from tacticli.replay.common import Runner, jsonable, sequential, spawn_seeds
from tacticli.replay.coopt import (
    COOPT_POLICIES,
    SWEEPS,
    CooptData,
    CooptResult,
    CooptRun,
    check_iterations,
    coopt_run,
    prepare_coopt,
    replay_coopt,
    summarize_coopt,
)
from tacticli.replay.folds import replay_identify_folds
from tacticli.replay.identify import (
    IDENTIFY_POLICIES,
    LEARN,
    IdentifyData,
    IdentifyResult,
    IdentifyRun,
    Presentation,
    identify_run,
    phase_metrics,
    prepare_identify,
    replay_identify,
    summarize_identify,
)
from tacticli.replay.statistics import (
    claim_calibration,
    mean_interval,
    ratio_interval,
)

__all__ = [
    "COOPT_POLICIES",
    "IDENTIFY_POLICIES",
    "LEARN",
    "SWEEPS",
    "CooptData",
    "CooptResult",
    "CooptRun",
    "IdentifyData",
    "IdentifyResult",
    "IdentifyRun",
    "Presentation",
    "Runner",
    "check_iterations",
    "claim_calibration",
    "coopt_run",
    "identify_run",
    "jsonable",
    "mean_interval",
    "phase_metrics",
    "prepare_coopt",
    "prepare_identify",
    "ratio_interval",
    "replay_coopt",
    "replay_identify",
    "replay_identify_folds",
    "sequential",
    "spawn_seeds",
    "summarize_coopt",
    "summarize_identify",
]
