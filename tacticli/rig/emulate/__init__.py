"""A sensor-bridge emulator: a session as TSF frames (or CSV lines) into a pty or serial port.

``session_frames(trials)`` lays trials out on one device clock (idle rest frames, a trial-start
event, the trial's frames in time order, a trial-end event, a gap) and encodes every frame.
``Emulator`` writes them at the real rate, ``speed`` times faster, or unpaced, injecting seeded
faults — junk bytes before a frame, one flipped bit in a frame, dropped frames — and counts exactly
what it injected. ``PtyPort`` / ``SerialPort`` are where the bytes go. ``Bridge`` answers the
host's commands (PROTOCOL.md 0x30/0x31) with the trials its ``Pools`` draw.

Modules: :mod:`~tacticli.rig.emulate.frames` (the wire layout),
:mod:`~tacticli.rig.emulate.faults` (the paced, faulting writer),
:mod:`~tacticli.rig.emulate.ports`, :mod:`~tacticli.rig.emulate.bridge` (trial sources and the
commanded bridge); everything is importable from here as before.
"""

from tacticli.rig.emulate.bridge import (
    Bridge,
    BridgeStats,
    Pools,
    coopt_draws,
    replay_draws,
    simulated_trials,
    trials_from_file,
)
from tacticli.rig.emulate.faults import (
    Emulator,
    EmulatorStats,
    Faults,
    expected_frames,
    expected_lost,
)
from tacticli.rig.emulate.frames import (
    Layout,
    WireFrame,
    as_sent,
    csv_lines,
    session_frames,
    shift_taxels,
)
from tacticli.rig.emulate.ports import PtyPort, ReaderGone, SerialPort

__all__ = [
    "Bridge",
    "BridgeStats",
    "Emulator",
    "EmulatorStats",
    "Faults",
    "Layout",
    "Pools",
    "PtyPort",
    "ReaderGone",
    "SerialPort",
    "WireFrame",
    "as_sent",
    "coopt_draws",
    "csv_lines",
    "expected_frames",
    "expected_lost",
    "replay_draws",
    "session_frames",
    "shift_taxels",
    "simulated_trials",
    "trials_from_file",
]
