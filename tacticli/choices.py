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


def density_conflict(covariance: str, density: str) -> str | None:
    """Why a density the user chose does not go with ``covariance`` (None: it does).

    ``auto`` chooses each pair's density itself, among Gaussian and Student-t candidates; asked
    for ``student`` it keeps to the Student-t ones, but an asked-for ``gaussian`` (the default's
    value) would not be honoured: auto may still pick Student-t. The CLI and recipes call this
    only for a density given explicitly, so the default stays what it is.
    """
    if covariance == "auto" and density == "gaussian":
        return (
            "covariance auto chooses each pair's density (Gaussian or Student-t), so density "
            "gaussian would not be honoured; for Gaussian densities give a fixed covariance "
            "(full, diag, pooled or shrunk), or drop the density to let auto choose"
        )
    return None
