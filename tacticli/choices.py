"""The names of the library's choices, importable without numpy.

Command-line options list them (``click.Choice``) when their module is imported, so ``--help``
would otherwise import the numerical code that implements them; the implementing modules take
their names from here.
"""

from __future__ import annotations

COVARIANCES = ("auto", "full", "diag", "pooled", "shrunk")  # tacticli.beliefs.covariance
# the covariance every command, recipe step and best_pair_accuracy use unless told
DEFAULT_COVARIANCE = "auto"
DENSITIES = ("gaussian", "student")  # tacticli.beliefs.densities
CALIBRATIONS = ("temperature", "none")  # tacticli.beliefs.selection
