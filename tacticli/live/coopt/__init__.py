"""Live co-optimisation (Scimeca 2020 online) over a serial port.

The protocol is ``replay coopt``'s (:mod:`tacticli.replay.coopt`), driven by the same pure
:class:`~tacticli.replay.coopt.Cooptimiser`: the initial belief is one trial per object under
every pair of the grid; then each iteration the policy picks a pair and each object is presented
in turn (objects sorted by name, as the paper's robot visited them) for one more trial under it;
the pair's beliefs and held-out beliefs are updated incrementally. The held-out accuracy of a
pair is estimated on the trials gathered so far (``held_out="gathered"``: a live session has no
others), so the same trials give ``coopt_run(..., held_out="gathered")``'s numbers exactly.

Morphologies (filters) are changed by hand: the operator is asked to mount one only when the
next pair needs another than the one on (:class:`OperatorMount`, ``--mount operator``: a
prompt on stdin, Enter when mounted, ``q`` stops), and every mount is counted (the first one
included). PROTOCOL.md has no "mount" command: with :class:`RigMount` (``--mount rig``) nothing
is asked and the rig is trusted to mount what the "perform movement" command's ``morphology``
field names (a bridge that cannot refuses; the emulator serves that pair's trials). The initial
round visits the morphologies in turn (one mount each). ``per_second`` weighs the bayes choice
by robot time: an iteration costs ``objects × the movement's duration`` plus ``change_s`` when
it needs a mount.

Movements are made as ``explore identify`` makes them (:class:`~tacticli.live.identify.RigLink`:
the command channel, a robot command or the operator; the "perform movement" JSON also names the
``object`` the host asked for); trials are recorded by the same
:class:`~tacticli.rig.serial.Acquisition` as ``acquire serial`` (crash-safe), labelled with the
presented object. A pair the rig refuses (the emulator has no unused trial left) is exhausted
and no longer offered; a movement that fails or times out is retried twice, then the session
stops. The best pair reported (each iteration, and at the end) is the pair the policy chose
whose held-out accuracy, with every trial gathered so far, is highest
(:meth:`~tacticli.replay.coopt.Cooptimiser.final`); the running maximum of the chosen pairs'
accuracies (``best_so_far``, Fig. 7's curve) is reported beside it. Every iteration is one
JSON record on ``/tacticli/decision`` (:data:`COOPT_DECISION_SCHEMA`), so ``replay session``
re-runs it.

Modules: :mod:`~tacticli.live.coopt.records` (the decision schema, options, result),
:mod:`~tacticli.live.coopt.mounts`, :mod:`~tacticli.live.coopt.session` (the loop); every name
is importable from here as before.
"""

from tacticli.live.coopt.mounts import OperatorMount, RigMount
from tacticli.live.coopt.records import (
    COOPT_DECISION_SCHEMA,
    ROW_KEYS,
    CooptOptions,
    CooptResult,
)
from tacticli.live.coopt.session import explore_coopt, grid_pairs

__all__ = [
    "COOPT_DECISION_SCHEMA",
    "ROW_KEYS",
    "CooptOptions",
    "CooptResult",
    "OperatorMount",
    "RigMount",
    "explore_coopt",
    "grid_pairs",
]
