"""A BioTac trial's signals and the pieces the features are made of: a finger's channels, the
displacement in mm and the force, window means, contact onset, band-pass filters, band power."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.signal import butter, sosfiltfilt

from tacticli.errors import InputError
from tacticli.records import (
    BIOTAC_CHANNELS,
    BIOTAC_FRAME_HZ,
    Trial,
)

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
