"""The serial side of a real rig: the TSF codec (``tsf``), acquisition from a port (``serial``)
and a sensor-bridge emulator (``emulate``). Simulated rigs live in ``tacticli.sim``."""
