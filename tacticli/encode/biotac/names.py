"""The BioTac features by name: what each means (:data:`FEATURES`), the rich set, the signals each
needs and the defaults per movement kind."""

from __future__ import annotations

from tacticli.features import BIOTAC_FEATURES

FEATURES = BIOTAC_FEATURES  # features.py describes a table's biotac columns with them
RICH: tuple[str, ...] = (
    "texture",
    "roughness",
    "fineness",
    "pac_bands",
    "thermal",
    "thermal_mean",
    "tdc_delta",
    "pdc_delta",
    "electrodes_total",
    "electrode_deltas",
)
# BioTac channels each feature reads (a BioTac SP log may hold electrodes only): a feature whose
# channel a trial lacks is refused naming both; "rich" keeps only the features a trial supports.
NEEDS: dict[str, tuple[str, ...]] = {
    "compliance": ("electrodes",),
    "texture": ("pac",),
    "roughness": ("pac",),
    "fineness": ("pac",),
    "traction": ("pac",),
    "pac_bands": ("pac",),
    "thermal": ("tac",),
    "thermal_mean": ("tac",),
    "tdc_delta": ("tdc",),
    "pdc_delta": ("pdc",),
    "electrodes_total": ("electrodes",),
    "electrode_deltas": ("electrodes",),
}
QUANTISATION_VAR = 1.0 / 12.0  # counts²: the noise power of rounding to whole ADC counts
VIBRATION = ("texture", "roughness", "fineness", "pac_bands", "traction")
DEFAULT_FEATURES: dict[str, tuple[str, ...]] = {
    "press": ("compliance",),
    "slide": ("texture",),
    "static": ("thermal",),
    "hold": ("compliance", "thermal"),
}
DEFAULT_ONSET: dict[str, str] = {"hold": "start"}
