"""Generic per-trial CSV files -> tacticli sessions.

One CSV file per trial, a header row, one row per frame. Columns are recognised by name
(case-insensitive, ``_`` optional before an index, leading zeros allowed):

=================  ======================================================================
field              recognised column names
=================  ======================================================================
time               ``t``/``time``/``timestamp`` (seconds, or ``--time-unit``),
                   ``t_s``/``t_ms``/``t_us``/``t_ns`` (and ``time_us``, ...)
electrodes         ``e1..eN``, ``ele1..eleN``, ``electrode_1..electrode_N`` (BioTac: 19)
pdc, tac, tdc      ``pdc``, ``tac``, ``tdc``
pac                ``pac1..pacN`` (BioTac: 22 per frame)
taxels             ``taxel1..taxelN`` (CySkin)
disp_<unit>        ``disp_mm``, ``disp_m``, ``disp_um`` or ``disp_mm_x``/``disp_mm_1``, ...
effort             ``effort``, ``effort_x``/``effort_1``, ...
=================  ======================================================================

Anything else needs ``--columns`` (``field=glob`` pairs, e.g. ``electrodes=E*,pdc=P``;
``ignore=glob`` drops columns); an unknown column is an error naming the file and the column.
Indexed columns are ordered by their number. Sensor values must be integers (they are raw ADC
counts) and are stored exactly; times are converted to integer ns exactly (decimal arithmetic).

Labels come from the path: ``--labels '{object}/{object}_{trial}_bio.csv'`` matches the end of
each path; every ``{name}`` becomes a label, ``*`` matches anything within one folder level;
``{name:d}`` matches digits and ``{name:a}`` letters (``{object}{trial:d}.csv`` reads
``mug12.csv``). ``--labels-regex`` takes a Python regex with named groups instead, and
``--labels-csv`` a mapping file (a ``file`` column, then one column per label) for names that
follow no pattern.
``{object}``, ``{movement}``, ``{morphology}``, ``{session}`` fill the trial's own fields
(``{object}`` is also kept as the ``object`` label) and ``{trial}`` only names the trial.
The trial id is the file's path relative to the glob's fixed prefix, without its suffix.

Timing: with a time column, its values (shifted to start at 0 if negative) are the device
times; trials keep their own times when they do not overlap the previous trial, and are placed
1 s after it otherwise. Without a time column, frames are ``1 / rate`` apart (BioTac 100 Hz,
CySkin 50 Hz unless ``--rate-hz``).
"""

from __future__ import annotations

from tacticli.importers.csv.columns import (  # noqa: F401
    _AXIS,
    _DISP,
    _EFFORT,
    _EXPECTED,
    _FINGER,
    _INDEXED,
    _TIME,
    DEFAULT_RATE_HZ,
    DEFAULT_STREAM,
    FINGERS,
    MULTI,
    REQUIRED,
    SCALAR,
    SENSOR_DTYPE,
    TRIAL_GAP_NS,
    ColumnPlan,
    _axis,
    _finger_stream,
    _known_field,
    _number_key,
    _read_streams,
    _recognise,
    parse_columns,
    plan_columns,
    read_csv_streams,
)
from tacticli.importers.csv.labels import (  # noqa: F401
    _KIND,
    _PLACEHOLDER,
    SPECIAL,
    label_regex,
    mapped_labels,
    path_labels,
    read_labels_csv,
    user_regex,
)
from tacticli.importers.csv.trials import (
    csv_files,
    import_csv,
    read_csv_trials,
)

__all__ = [
    "DEFAULT_RATE_HZ",
    "DEFAULT_STREAM",
    "FINGERS",
    "MULTI",
    "REQUIRED",
    "SCALAR",
    "SENSOR_DTYPE",
    "SPECIAL",
    "TRIAL_GAP_NS",
    "ColumnPlan",
    "csv_files",
    "import_csv",
    "label_regex",
    "mapped_labels",
    "parse_columns",
    "path_labels",
    "plan_columns",
    "read_csv_streams",
    "read_csv_trials",
    "read_labels_csv",
    "user_regex",
]
