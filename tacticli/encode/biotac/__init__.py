"""BioTac features (Xu, Loeb & Fishel 2013, eq. 1–3; Fishel & Loeb 2012; DESIGN §5).

Signals per finger stream ``biotac/<finger>``: ``electrodes`` (T, 19), ``pdc``, ``tac``, ``tdc``
(T,), ``pac`` (T, 22): 22 pressure samples per 10 ms frame, flattened to one 2.2 kHz signal.
Displacement: the first ``robot/*`` stream with a ``disp_<unit>`` field (mm, m, um or cm; a
(T, k) vector uses its Euclidean change), e.g. a probe's position or a gripper's ``disp_m``.

Times (seconds after contact onset; every window is clipped to the trial's end):

- **contact onset**: ``onset="pdc"``: the first frame where PDC exceeds its baseline (median of
  the first ``baseline_s``) by ``onset_threshold`` ADC counts (error if it never does);
  ``"auto"``: that, else the first frame (the trial started in contact); ``"start"``: the first
  frame. Default per movement kind: ``"start"`` for ``hold`` (PHAC-2's HOLD begins with the gripper
  already on the object), ``"auto"`` otherwise.
- reference values: means over ``[onset, onset + ref_s]``; read-outs: means over the ``avg_s``
  before the read-out time.

Features (names for ``features``):

- ``compliance`` = ln((ΔE + 1) / (Δd_mm + 0.001)): ΔE = Σ |ΔE_e| over ``electrodes`` (E18 by
  default, 1-based; ``"all"`` = E1–E19) and Δd the displacement, both from the reference to
  ``compliance_s`` (4 s: Xu's hold to steady state). One ADC count and one micrometre keep the log
  finite when nothing changed (Xu's eq. 1 writes ``log``: natural log here).
- ``texture`` = log10 var(PAC band-passed ``band`` = 20–500 Hz) over the middle ``texture_span``
  (25–75 %) of the contact (Xu: the middle 1.4 cm of the slide). Butterworth order 4,
  zero-phase (``sosfiltfilt``) over the whole contact, then the span is cut out.
- ``thermal`` = ΔTAC: TAC at ``thermal_s`` (15 s, Xu) minus its reference; for PHAC's 10 s HOLD
  the read-out is the end of the hold. ``thermal_mean``: mean TAC over the window minus the
  reference (heat flow integrated); ``tdc_delta``: the same change as ``thermal`` for TDC.
- Fishel & Loeb 2012: ``roughness`` = log10 of the PAC power in ``band`` (Welch PSD, same span);
  ``fineness`` = spectral centroid (Hz) of that PSD; ``traction`` = mean tangential over mean
  normal force over the span, from a ``force_n`` (T, 3) field (z normal) when a stream has one.
- ``pac_bands``: log10 power in each of ``bands`` (named ``band_20_50``, ...): the variance over
  the span of the contact band-passed to that band (Parseval), so a short span needs no
  frequency resolution, unlike a Welch PSD that has fewer bins than a narrow band needs.

Never NaN. Every power has the ADC's quantisation noise added (1/12 count², white over 0..fs/2,
so a band gets its share): a constant or saturated PAC gives the floor (and fineness the band's
centre), never log10(0). A vibration feature needs its span to hold at least ``min_cycles`` (2)
cycles of the lowest frequency it measures (20 Hz: 0.1 s, i.e. a 0.2 s contact by default):
a shorter contact (a late onset) is refused with an error naming the trial, as is a value that is
still not finite (NaN in a recorded signal, a traction without normal force).

``features="rich"``: every descriptor the pair's trials support: texture, roughness, fineness,
pac_bands, thermal, thermal_mean, tdc_delta, pdc_delta, electrodes_total, electrode_deltas, and
compliance / traction when every trial of the pair has a displacement / force stream.
- ``pdc_delta``: PDC at ``compliance_s`` minus its baseline; ``electrodes_total``: Σ |ΔE| over
  all 19 electrodes at ``compliance_s``; ``electrode_deltas``: each ΔE (``e1_delta`` ...).

Default features, one per movement as in Xu: ``press`` -> compliance, ``slide`` -> texture,
``static`` -> thermal, and ``hold`` (press and keep, PHAC-2) -> compliance, thermal.
Several fingers: ``fingers="mean"`` averages each feature over fingers, ``"each"`` keeps one
column per finger (``compliance[F0]``), a finger name (``"F1"``) uses that finger only.
"""

from __future__ import annotations

from tacticli.encode.biotac.encoder import (
    BioTacFeatures,
)
from tacticli.encode.biotac.names import (
    DEFAULT_FEATURES,
    DEFAULT_ONSET,
    FEATURES,
    NEEDS,
    QUANTISATION_VAR,
    RICH,
    VIBRATION,
)
from tacticli.encode.biotac.signals import (  # noqa: F401
    _UNITS_MM,
    FingerSignals,
    _pac_hz,
    band_power,
    bandpass,
    channels_of,
    contact_onset,
    displacement_mm,
    finger_signals,
    force_n,
    groups_of,
    window_mean,
)

__all__ = [
    "DEFAULT_FEATURES",
    "DEFAULT_ONSET",
    "FEATURES",
    "NEEDS",
    "QUANTISATION_VAR",
    "RICH",
    "VIBRATION",
    "BioTacFeatures",
    "FingerSignals",
    "band_power",
    "bandpass",
    "channels_of",
    "contact_onset",
    "displacement_mm",
    "finger_signals",
    "force_n",
    "groups_of",
    "window_mean",
]
