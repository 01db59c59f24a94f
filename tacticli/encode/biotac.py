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

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from scipy.signal import butter, sosfiltfilt, welch

from tacticli.encode.base import Params, check_data, rows_of
from tacticli.errors import InputError, NotFittedError
from tacticli.features import FeatureTable, concat_features
from tacticli.records import (
    BIOTAC_CHANNELS,
    BIOTAC_FRAME_HZ,
    BIOTAC_N_ELECTRODES,
    BIOTAC_SP_N_ELECTRODES,
    Trial,
)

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
_UNITS_MM = {"mm": 1.0, "m": 1000.0, "um": 1e-3, "cm": 10.0}


@dataclass(frozen=True)
class FingerSignals:
    """One BioTac's frames: ``t_ns`` (T,), ``electrodes`` (T, 19), ``pdc``/``tac``/``tdc`` (T,),
    ``pac`` (T*22,) the flattened vibration signal sampled at ``pac_hz``."""

    t_ns: np.ndarray
    electrodes: np.ndarray
    pdc: np.ndarray
    tac: np.ndarray
    tdc: np.ndarray
    pac: np.ndarray
    pac_hz: float
    channels: tuple[str, ...] = BIOTAC_CHANNELS


def channels_of(trial: Trial, key: str) -> tuple[str, ...]:
    """The BioTac channels stream ``key`` of ``trial`` holds."""
    return tuple(c for c in BIOTAC_CHANNELS if c in trial.streams[key].fields)


def _pac_hz(trial: Trial, key: str) -> float:
    """PAC sampling rate of a stream: frames per second times PAC samples per frame."""
    s = trial.streams[key]
    if "pac" not in s.fields or len(s) < 2:
        return 0.0
    dt = float(np.median(np.diff(np.asarray(s.t_ns, np.int64))))
    width = np.asarray(s["pac"]).reshape(len(s), -1).shape[1]
    return (1e9 / dt if dt > 0 else BIOTAC_FRAME_HZ) * width


def finger_signals(trial: Trial, key: str) -> FingerSignals:
    """One finger's signals; a channel the stream lacks is an empty array (``channels`` says
    which are there)."""
    s = trial.streams[key]
    t = np.asarray(s.t_ns, dtype=np.int64)
    have = channels_of(trial, key)
    if not have:
        raise InputError(f"trial {trial.trial_id}: stream {key} has no BioTac channel", field=key)
    empty = np.empty(0)
    pac = np.asarray(s["pac"], dtype=float) if "pac" in have else np.empty((len(t), 0))
    pac = pac.reshape(len(pac), -1)
    dt = np.diff(t)
    frame_hz = 1e9 / float(np.median(dt)) if len(dt) and np.median(dt) > 0 else BIOTAC_FRAME_HZ
    return FingerSignals(
        t_ns=t,
        electrodes=np.asarray(s["electrodes"], dtype=float).reshape(len(t), -1)
        if "electrodes" in have
        else np.empty((len(t), 0)),
        pdc=np.asarray(s["pdc"], dtype=float).reshape(-1) if "pdc" in have else empty,
        tac=np.asarray(s["tac"], dtype=float).reshape(-1) if "tac" in have else empty,
        tdc=np.asarray(s["tdc"], dtype=float).reshape(-1) if "tdc" in have else empty,
        pac=pac.reshape(-1),
        pac_hz=frame_hz * max(pac.shape[1], 1),
        channels=have,
    )


def displacement_mm(trial: Trial) -> tuple[np.ndarray, np.ndarray] | None:
    """(t_ns (T,), disp_mm (T, k)) from the first robot stream with a ``disp_<unit>`` field."""
    for key in sorted(trial.streams):
        if not key.startswith("robot/"):
            continue
        s = trial.streams[key]
        for name, values in s.fields.items():
            if name.startswith("disp_"):
                unit = name[len("disp_") :]
                if unit not in _UNITS_MM:
                    raise InputError(
                        f"unknown displacement unit {unit!r} (mm, m, um, cm)",
                        field=f"{key}: {name}",
                    )
                v = np.asarray(values, dtype=float)
                return np.asarray(s.t_ns, np.int64), v.reshape(len(v), -1) * _UNITS_MM[unit]
    return None


def force_n(trial: Trial) -> tuple[np.ndarray, np.ndarray] | None:
    for key in sorted(trial.streams):
        s = trial.streams[key]
        if "force_n" in s.fields:
            return np.asarray(s.t_ns, np.int64), np.asarray(s["force_n"], float).reshape(
                len(s.t_ns), -1
            )
    return None


def groups_of(names: Sequence[str], bands: Sequence[tuple[float, float]]) -> tuple[str, ...]:
    """Feature groups behind column names (``band_20_50`` -> pac_bands, ``e3_delta`` ->
    electrode_deltas, ``texture[F0]`` -> texture)."""
    bands_names = {f"band_{lo:g}_{hi:g}" for lo, hi in bands}
    out: list[str] = []
    for n in names:
        base = n.split("[", 1)[0]
        g = (
            "pac_bands"
            if base in bands_names
            else "electrode_deltas"
            if base.endswith("_delta") and base[:1] == "e" and base[1:-6].isdigit()
            else base
        )
        if g not in out:
            out.append(g)
    return tuple(out)


# ------------------------------------------------------------------------------ signal pieces
def window_mean(t_ns: np.ndarray, values: np.ndarray, start_ns: float, end_ns: float) -> np.ndarray:
    """Mean of the samples within [start, end]; the value interpolated at the middle if none."""
    sel = (t_ns >= start_ns) & (t_ns <= end_ns)
    v = values.reshape(len(values), -1)
    if sel.any():
        return v[sel].mean(axis=0)
    mid = 0.5 * (start_ns + end_ns)
    return np.array([np.interp(mid, t_ns, v[:, j]) for j in range(v.shape[1])])


def contact_onset(
    pdc: np.ndarray, t_ns: np.ndarray, threshold: float, baseline_s: float
) -> int | None:
    """Index of the first frame where PDC exceeds its baseline by ``threshold``, else None.

    The baseline is the median PDC over the first ``baseline_s`` (at least the first frame)."""
    base_sel = t_ns <= t_ns[0] + baseline_s * 1e9
    base = float(np.median(pdc[base_sel])) if base_sel.any() else float(pdc[0])
    above = np.flatnonzero(pdc - base > threshold)
    return int(above[0]) if len(above) else None


def bandpass(x: np.ndarray, fs: float, band: Sequence[float], order: int = 4) -> np.ndarray:
    """Zero-phase Butterworth band-pass (``sosfiltfilt``) of a 1-D signal."""
    lo, hi = float(band[0]), float(band[1])
    if not 0 < lo < hi < fs / 2:
        raise InputError(
            f"band {lo}-{hi} Hz must lie within (0, {fs / 2:g}) Hz for {fs:g} Hz sampling",
            field="band",
        )
    sos = butter(order, [lo, hi], btype="bandpass", fs=fs, output="sos")
    padlen = 3 * (2 * len(sos) + 1)
    if len(x) <= padlen:
        raise InputError(f"vibration signal too short to filter ({len(x)} samples)", field="pac")
    return sosfiltfilt(sos, x - np.mean(x))


def band_power(psd_f: np.ndarray, psd: np.ndarray, lo: float, hi: float) -> float:
    sel = (psd_f >= lo) & (psd_f <= hi)
    return float(np.trapezoid(psd[sel], psd_f[sel])) if sel.sum() > 1 else float("nan")


# --------------------------------------------------------------------------------- encoder
class BioTacFeatures(Params):
    """Xu's compliance/texture/thermal and richer BioTac features per trial (module docstring).

    ``fit(trials)`` fixes each pair's feature list (``features_``: pair -> column names);
    ``transform(trials)`` returns a FeatureTable. Nothing is learned from the values, so a saved
    encoder encodes new trials identically.
    """

    kind: ClassVar[str] = "biotac"

    def __init__(
        self,
        features: str | Sequence[str] | None = None,
        electrodes: str | Sequence[int] = (18,),
        onset: str | None = None,
        onset_threshold: float = 10.0,
        baseline_s: float = 0.1,
        compliance_s: float = 4.0,
        thermal_s: float = 15.0,
        avg_s: float = 0.5,
        ref_s: float = 0.05,
        texture_span: Sequence[float] = (0.25, 0.75),
        band: Sequence[float] = (20.0, 500.0),
        bands: Sequence[Sequence[float]] = (
            (20.0, 50.0),
            (50.0, 100.0),
            (100.0, 200.0),
            (200.0, 500.0),
        ),
        filter_order: int = 4,
        fingers: str = "mean",
        min_cycles: float = 2.0,
    ):
        self.features = features
        self.electrodes = electrodes
        self.onset = onset
        self.onset_threshold = onset_threshold
        self.baseline_s = baseline_s
        self.compliance_s = compliance_s
        self.thermal_s = thermal_s
        self.avg_s = avg_s
        self.ref_s = ref_s
        self.texture_span = texture_span
        self.band = band
        self.bands = bands
        self.filter_order = filter_order
        self.fingers = fingers
        self.min_cycles = min_cycles

    # ------------------------------------------------------------------ configuration
    def feature_list(self, kind: str, trial: Trial | None = None) -> tuple[str, ...]:
        """Feature groups for a movement kind (``features`` param, else the kind's default).
        ``"rich"``: every group; compliance and traction only if ``trial`` (when given) has a
        displacement / force stream."""
        if self.features is None:
            if kind not in DEFAULT_FEATURES:
                raise InputError(
                    f"no default BioTac feature for movement kind {kind!r} "
                    f"(defaults: {', '.join(f'{k}={v[0]}' for k, v in DEFAULT_FEATURES.items())}"
                    "); give features",
                    field="features",
                )
            return DEFAULT_FEATURES[kind]
        if isinstance(self.features, str) and self.features.strip() == "rich":
            extra = {"compliance", "traction"}
            have = set(BIOTAC_CHANNELS)
            if trial is not None:
                extra = {"compliance"} if displacement_mm(trial) is not None else set()
                extra |= {"traction"} if force_n(trial) is not None else set()
                keys = self._fingers(trial)
                have = {c for k in keys for c in channels_of(trial, k)}
                top = max(hi for _, hi in [*self._bands(), tuple(self.band)])
                if "pac" in have and min(_pac_hz(trial, k) for k in keys) <= 2 * top:
                    have.discard("pac")  # e.g. a Shadow hand's 2 PAC samples a frame: 200 Hz
            return tuple(
                f for f in FEATURES if (f in RICH or f in extra) and set(NEEDS.get(f, ())) <= have
            )
        feats = (
            [f.strip() for f in self.features.split(",")]
            if isinstance(self.features, str)
            else list(self.features)
        )
        bad = [f for f in feats if f not in FEATURES]
        if bad or not feats:
            raise InputError(
                f"unknown feature {bad[0] if bad else '(none)'!r}; known: rich, "
                f"{', '.join(FEATURES)}",
                field="features",
            )
        return tuple(feats)

    def _groups(self, trial: Trial) -> tuple[str, ...]:
        """The feature groups of a trial: its pair's as fitted, else from the trial itself."""
        fitted = getattr(self, "features_", {}).get(trial.pair)
        if fitted is not None:
            return groups_of(fitted, self._bands())
        return self.feature_list(trial.movement.kind, trial)

    def _electrode_index(self, n: int = BIOTAC_SP_N_ELECTRODES) -> np.ndarray:
        """0-based indices of the configured electrodes among ``n`` (19, or 24 on an SP)."""
        e = self.electrodes
        if isinstance(e, str):
            if e == "all":
                return np.arange(n)
            e = [int(x) for x in e.replace("E", "").split(",")]
        idx = np.asarray(list(e), dtype=int) - 1
        if len(idx) == 0 or idx.min() < 0 or idx.max() >= n:
            raise InputError(
                f"electrodes are numbered 1..{n}, got {list(e)}",
                field="electrodes",
            )
        return idx

    def _check_channels(self, trial: Trial, groups: Sequence[str]) -> int:
        """Refuse a feature whose BioTac channel a finger of ``trial`` lacks (one line naming
        both); returns the trial's electrode count."""
        n_el = BIOTAC_N_ELECTRODES
        for key in self._fingers(trial):
            have = channels_of(trial, key)
            for g in groups:
                lacking = [c for c in NEEDS.get(g, ()) if c not in have]
                if lacking:
                    allowed = [f for f in FEATURES if set(NEEDS.get(f, ())) <= set(have)]
                    raise InputError(
                        f"trial {trial.trial_id}: feature {g} needs {', '.join(lacking)}, which "
                        f"{key} does not have (it has {', '.join(have) or 'nothing'}); its "
                        f"channels allow {', '.join(allowed) or 'no feature'}",
                        field="features",
                    )
            if "electrodes" in have:
                n_el = trial.streams[key]["electrodes"].shape[1]
        return n_el

    def _bands(self) -> list[tuple[float, float]]:
        return [(float(lo), float(hi)) for lo, hi in self.bands]

    def column_names(
        self,
        kind: str,
        groups: Sequence[str] | None = None,
        n_electrodes: int = BIOTAC_N_ELECTRODES,
    ) -> list[str]:
        names: list[str] = []
        for f in self.feature_list(kind) if groups is None else groups:
            if f == "pac_bands":
                names += [f"band_{lo:g}_{hi:g}" for lo, hi in self._bands()]
            elif f == "electrode_deltas":
                names += [f"e{i + 1}_delta" for i in range(n_electrodes)]
            else:
                names.append(f)
        return names

    # ------------------------------------------------------------------ extraction
    def _fingers(self, trial: Trial) -> list[str]:
        keys = sorted(k for k in trial.streams if k.startswith("biotac/"))
        if not keys:
            raise InputError(
                f"trial {trial.trial_id} has no biotac/* stream "
                f"(has {', '.join(trial.streams) or 'none'})",
                field="streams",
            )
        if self.fingers in ("mean", "each"):
            return keys
        key = f"biotac/{self.fingers}"
        if key not in keys:
            raise InputError(
                f"trial {trial.trial_id} has no finger {self.fingers!r} ({', '.join(keys)})",
                field="fingers",
            )
        return [key]

    def finger_features(self, trial: Trial, key: str) -> dict[str, float]:
        """Feature values of one finger of one trial, by column name."""
        kind = trial.movement.kind
        sig = finger_signals(trial, key)
        t = sig.t_ns
        if len(t) < 2:
            raise InputError(f"trial {trial.trial_id}: {key} has {len(t)} frames", field=key)
        mode = self.onset or DEFAULT_ONSET.get(kind, "auto")
        if mode not in ("pdc", "auto", "start"):
            raise InputError(f"onset must be 'pdc', 'auto' or 'start', got {mode!r}", field="onset")
        if mode == "pdc" and "pdc" not in sig.channels:
            raise InputError(
                f"trial {trial.trial_id}: onset 'pdc' needs PDC, which {key} does not have "
                f"(it has {', '.join(sig.channels)}); use --onset start",
                field=f"{key}: pdc",
            )
        # without PDC, "auto" falls back to the first frame, as it does when PDC never rises
        i_on = (
            0
            if mode == "start" or "pdc" not in sig.channels
            else contact_onset(sig.pdc, t, self.onset_threshold, self.baseline_s)
        )
        if i_on is None:
            if mode == "pdc":
                raise InputError(
                    f"trial {trial.trial_id}: PDC never rises {self.onset_threshold:g} counts "
                    "above its baseline (no contact)",
                    field=f"{key}: pdc",
                )
            i_on = 0
        t_on, t_end = float(t[i_on]), float(t[-1])
        ref = (t_on, t_on + self.ref_s * 1e9)

        def read(at_s: float) -> tuple[float, float]:
            end = min(t_on + at_s * 1e9, t_end)
            return end - self.avg_s * 1e9, end

        out: dict[str, float] = {}
        names = self._groups(trial)
        if {"compliance", "electrodes_total", "electrode_deltas", "pdc_delta"} & set(names):
            win = read(self.compliance_s)
            dE = window_mean(t, sig.electrodes, *win) - window_mean(t, sig.electrodes, *ref)
            if "compliance" in names:
                disp = displacement_mm(trial)
                if disp is None:
                    raise InputError(
                        f"trial {trial.trial_id}: compliance needs a robot/* stream with "
                        "a disp_<unit> field",
                        field="robot/*: disp_*",
                    )
                td, d = disp
                dd = float(np.linalg.norm(window_mean(td, d, *win) - window_mean(td, d, *ref)))
                dEsum = float(np.abs(dE[self._electrode_index(len(dE))]).sum())
                out["compliance"] = float(np.log((dEsum + 1.0) / (dd + 1e-3)))
            if "electrodes_total" in names:
                out["electrodes_total"] = float(np.abs(dE).sum())
            if "electrode_deltas" in names:
                out.update({f"e{i + 1}_delta": float(v) for i, v in enumerate(dE)})
            if "pdc_delta" in names:
                base_sel = t <= t[0] + self.baseline_s * 1e9
                out["pdc_delta"] = float(
                    window_mean(t, sig.pdc, *win)[0] - np.median(sig.pdc[base_sel])
                )
        if {"thermal", "thermal_mean", "tdc_delta"} & set(names):
            win = read(self.thermal_s)
            tac_ref = float(window_mean(t, sig.tac, *ref)[0])
            if "thermal" in names:
                out["thermal"] = float(window_mean(t, sig.tac, *win)[0]) - tac_ref
            if "thermal_mean" in names:
                out["thermal_mean"] = float(window_mean(t, sig.tac, t_on, win[1])[0]) - tac_ref
            if "tdc_delta" in names:
                out["tdc_delta"] = float(
                    window_mean(t, sig.tdc, *win)[0] - window_mean(t, sig.tdc, *ref)[0]
                )
        if set(VIBRATION) & set(names):
            out.update(self._vibration(trial, key, sig, i_on, names))
        return out

    def _span(self, n: int) -> slice:
        a, b = (float(v) for v in self.texture_span)
        if not 0.0 <= a < b <= 1.0:
            raise InputError(
                f"texture_span must be 0 <= start < end <= 1, got {self.texture_span}",
                field="texture_span",
            )
        start = round(a * n)
        return slice(start, max(round(b * n), start + 1))

    def _vibration(
        self, trial: Trial, key: str, sig: FingerSignals, i_on: int, names: Sequence[str]
    ) -> dict[str, float]:
        per = len(sig.pac) // len(sig.t_ns)
        fs = sig.pac_hz
        x = sig.pac[i_on * per :]
        span = self._span(len(x))
        lo, hi = (float(v) for v in self.band)
        lows = [lo] if {"texture", "roughness", "fineness"} & set(names) else []
        lows += [a for a, _ in self._bands()] if "pac_bands" in names else []
        if lows:
            need = self.min_cycles / min(lows)
            have = (span.stop - span.start) / fs
            if have < need:
                raise InputError(
                    f"trial {trial.trial_id}: {key}: {len(x) / fs:.3f} s of contact after onset, "
                    f"its middle {have:.3f} s; the vibration features need {self.min_cycles:g} "
                    f"cycles of {min(lows):g} Hz ({need:.3f} s): too short a contact or a late "
                    "onset (leave the trial out, or lower min_cycles / the band)",
                    field=f"{key}: pac",
                )
        q = QUANTISATION_VAR / (fs / 2)  # white quantisation noise, counts² per Hz
        out: dict[str, float] = {}
        if {"texture", "roughness", "fineness"} & set(names):
            y = bandpass(x, fs, self.band, self.filter_order)[span]
            if "texture" in names:
                out["texture"] = float(np.log10(np.var(y) + q * (hi - lo)))
            if {"roughness", "fineness"} & set(names):
                f, p = welch(y, fs=fs, nperseg=min(len(y), 256))
                p = p + q
                sel = (f >= lo) & (f <= hi)
                if "roughness" in names:
                    out["roughness"] = float(np.log10(band_power(f, p, lo, hi)))
                if "fineness" in names:
                    out["fineness"] = float(np.sum(f[sel] * p[sel]) / np.sum(p[sel]))
        if "pac_bands" in names:
            for a, b in self._bands():
                yb = bandpass(x, fs, (a, b), self.filter_order)[span]
                out[f"band_{a:g}_{b:g}"] = float(np.log10(np.var(yb) + q * (b - a)))
        if "traction" in names:
            fr = force_n(trial)
            if fr is None:
                raise InputError(
                    f"trial {trial.trial_id}: traction needs a force_n (T, 3) field",
                    field="force_n",
                )
            tf, F = fr
            fspan = self._span(int(np.sum(tf >= sig.t_ns[i_on])))
            Fc = F[tf >= sig.t_ns[i_on]][fspan]
            normal = float(np.abs(Fc[:, 2]).mean()) if len(Fc) else 0.0
            if not normal > 0:
                raise InputError(
                    f"trial {trial.trial_id}: traction needs a normal force, but mean |Fz| over "
                    "the span is 0",
                    field="force_n",
                )
            out["traction"] = float(np.linalg.norm(Fc[:, :2], axis=1).mean() / normal)
        return out

    def extract(self, trial: Trial) -> np.ndarray:
        """(d,) feature values of one trial in column order (fingers combined); every value
        finite, or an error naming the trial, the feature and why."""
        groups = self._groups(trial)
        names = self.column_names(trial.movement.kind, groups, self._check_channels(trial, groups))
        keys = self._fingers(trial)
        per = [self.finger_features(trial, k) for k in keys]
        vals = np.array([[f[n] for n in names] for f in per])
        bad = np.argwhere(~np.isfinite(vals))
        if len(bad):
            k, j = bad[0]
            raise InputError(
                f"trial {trial.trial_id}: {names[j]} of {keys[k]} is {vals[k, j]} (a recorded "
                "signal holds NaN or inf)",
                field=f"{keys[k]}: {names[j]}",
            )
        if self.fingers == "each":
            return vals.reshape(-1)
        return vals.mean(axis=0)

    def _pair_names(self, trial: Trial) -> list[str]:
        groups = self._groups(trial)
        names = self.column_names(trial.movement.kind, groups, self._check_channels(trial, groups))
        if self.fingers == "each":
            return [f"{n}[{k.split('/', 1)[1]}]" for k in self._fingers(trial) for n in names]
        return names

    # ------------------------------------------------------------------ sklearn contract
    def fit(self, trials: Sequence[Trial], y: Any | None = None) -> BioTacFeatures:
        trials = check_data(trials)
        if isinstance(trials, FeatureTable):
            raise InputError("BioTac features are computed from trials, not from a features table")
        self._electrode_index()
        if hasattr(self, "features_"):
            del self.features_  # a refit decides the pairs' groups afresh
        groups: dict[str, tuple[str, ...]] = {}
        for t in trials:  # a pair keeps the groups every one of its trials supports ("rich")
            g = self.feature_list(t.movement.kind, t)
            groups[t.pair] = tuple(x for x in groups.get(t.pair, g) if x in g)
        feats: dict[str, list[str]] = {}
        for t in trials:
            n_el = self._check_channels(t, groups[t.pair])
            names = self.column_names(t.movement.kind, groups[t.pair], n_el)
            if self.fingers == "each":
                names = [f"{n}[{k.split('/', 1)[1]}]" for k in self._fingers(t) for n in names]
            if feats.setdefault(t.pair, names) != names:
                raise InputError(
                    f"pair {t.pair}: trials differ in movement kind or fingers", field="pair"
                )
        self.features_ = feats
        return self

    def transform(self, trials: Sequence[Trial], progress: Any | None = None) -> FeatureTable:
        if not hasattr(self, "features_"):
            raise NotFittedError(
                "this BioTacFeatures is not fitted yet: call fit() or load a saved encoder"
            )
        trials = check_data(trials)
        if isinstance(trials, FeatureTable):
            raise InputError("BioTac features are computed from trials, not from a features table")
        rows = rows_of(trials)
        pair = rows.pair
        names: dict[str, list[str]] = {}
        values: list[np.ndarray] = []
        for t in trials:
            nm = self.features_.get(t.pair) or self._pair_names(t)
            if names.setdefault(t.pair, nm) != self._pair_names(t):
                raise InputError(
                    f"trial {t.trial_id}: pair {t.pair} encodes as {names[t.pair]}", field="pair"
                )
            values.append(self.extract(t))
            if progress is not None:
                progress(1)
        blocks = {
            p: np.vstack([v for v, q in zip(values, pair, strict=True) if q == p]) for p in names
        }
        return rows.table(concat_features(blocks, pair), names, self.to_dict())

    def fit_transform(
        self, trials: Sequence[Trial], y: Any | None = None, **_: Any
    ) -> FeatureTable:
        trials = check_data(trials)
        return self.fit(trials).transform(trials)

    def prepare(self, trials: Sequence[Trial]) -> FeatureTable:
        """The features of every trial: nothing is learned from values, so evaluation splits
        can share them (``tacticli.evaluate``)."""
        return self.fit_transform(trials)

    def to_dict(self) -> dict[str, Any]:
        if not hasattr(self, "features_"):
            raise NotFittedError("this BioTacFeatures is not fitted yet")
        params = self.get_params()
        params["texture_span"] = list(params["texture_span"])
        params["band"] = list(params["band"])
        params["bands"] = [list(b) for b in params["bands"]]
        if not isinstance(params["electrodes"], str):
            params["electrodes"] = [int(e) for e in params["electrodes"]]
        if params["features"] is not None and not isinstance(params["features"], str):
            params["features"] = list(params["features"])
        return {
            "kind": self.kind,
            "params": params,
            "pairs": {p: list(v) for p, v in self.features_.items()},
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> BioTacFeatures:
        p = dict(d.get("params", {}))
        for key in ("texture_span", "band"):
            if key in p:
                p[key] = tuple(p[key])
        if "bands" in p:
            p["bands"] = tuple(tuple(b) for b in p["bands"])
        if isinstance(p.get("electrodes"), list):
            p["electrodes"] = tuple(p["electrodes"])
        enc = cls(**p)
        enc.features_ = {k: list(v) for k, v in dict(d.get("pairs", {})).items()}
        return enc
