"""Acquisition from a real rig over a serial port: TSF or line mode in, labelled trials out to MCAP.

A background thread reads the port (pyserial; ``serial_for_url`` also takes a pty path) and parses
frames as they come, so nothing backs up while the operator is at a prompt. The main thread cuts
trials — by a fixed duration, by the contact trigger, or by the bridge's event frames — and writes
every frame of a trial as it arrives through ``SessionWriter.begin_trial / write_frame /
end_trial``, flushing about once a second, so Ctrl-C, a closed port or a killed process loses at
most the open chunk. Frames outside trials are parsed and counted, not stored. BioTac SP frames
(type 0x04, docs/tsf-biotac-sp.md) are stored with the channels they carry; the others are absent.

Contact trigger (as the papers start a touch on contact): after arming, the first
``baseline_frames`` frames of the trigger stream give a baseline mean and noise sigma of its
signal (BioTac PDC; without PDC, as a BioTac SP of electrodes only, the electrodes' summed
distance from their first frame; CySkin taxel sum); contact is the first frame above
mean + k * max(sigma, min_sigma). The trial keeps ``pre_s`` seconds before onset and lasts
``duration_s`` after it; before the next baseline the signal must fall halfway back from the
trial's peak to its baseline (or below the threshold, whichever is higher), so a slowly drifting
rest level is no obstacle.
"""

from __future__ import annotations

from tacticli.rig.serial.acquisition import (  # noqa: F401
    _BIOTAC_TYPES,
    _DATA_TYPES,
    TRIGGERS,
    AcquireResult,
    Acquisition,
    Trigger,
    _replace_sensor,
    acquire_serial,
    stream_name,
)
from tacticli.rig.serial.plan import (
    RATES_HZ,
    SENSORS,
    Plan,
    Prompter,
    TrialSpec,
    load_plan,
)
from tacticli.rig.serial.port import (  # noqa: F401
    PortReader,
    _End,
    make_parser,
    open_port,
)

__all__ = [
    "RATES_HZ",
    "SENSORS",
    "TRIGGERS",
    "AcquireResult",
    "Acquisition",
    "Plan",
    "PortReader",
    "Prompter",
    "TrialSpec",
    "Trigger",
    "acquire_serial",
    "load_plan",
    "make_parser",
    "open_port",
    "stream_name",
]
