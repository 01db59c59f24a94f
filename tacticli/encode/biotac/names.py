"""The BioTac features by name: what each means (:data:`FEATURES`), the rich set, the signals each
needs and the defaults per movement kind."""

from __future__ import annotations

FEATURES: dict[str, str] = {
    "compliance": "ln((ΔE + 1) / (Δdisp_mm + 0.001)) over the configured electrodes, onset to "
    "compliance_s (needs a robot/* disp_<unit> stream)",
    "texture": "log10 var(PAC band-passed 20-500 Hz) over the middle of the contact, counts²",
    "thermal": "ΔTAC from contact onset to thermal_s, counts",
    "thermal_mean": "mean TAC over the thermal window minus the onset value, counts",
    "tdc_delta": "ΔTDC from contact onset to thermal_s, counts",
    "roughness": "log10 PAC power in the band (Welch PSD over the span), counts²",
    "fineness": "spectral centroid of PAC in the band, Hz",
    "traction": "mean tangential / mean normal force over the span (needs a force_n field)",
    "pac_bands": "log10 PAC power per band: band_20_50, band_50_100, band_100_200, band_200_500",
    "pdc_delta": "PDC at compliance_s minus its pre-contact baseline, counts",
    "electrodes_total": "sum of |ΔE| over all electrodes (19; 24 on a BioTac SP) at "
    "compliance_s, counts",
    "electrode_deltas": "each electrode's change at compliance_s: e1_delta..e19_delta "
    "(..e24_delta on a BioTac SP), counts",
}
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
