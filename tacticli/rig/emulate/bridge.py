"""Trial sources for the emulator and a bridge that answers the host's commands
(PROTOCOL.md 0x30/0x31) by streaming the trials its pools draw."""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from tacticli.errors import InputError
from tacticli.records import Trial
from tacticli.rig import tsf
from tacticli.rig.emulate.faults import Emulator, EmulatorStats, Faults
from tacticli.rig.emulate.frames import Layout, WireFrame, shift_taxels
from tacticli.rig.emulate.ports import PtyPort, ReaderGone


def trials_from_file(path: str, **filters: Any) -> Iterator[Trial]:
    """A recorded session (MCAP file or folder) as a trial source."""
    from tacticli.store.cache import read_cached

    yield from read_cached(path, **filters)


def simulated_trials(
    sensor: str,
    n: int,
    obj: str | None = None,
    movement: str | None = None,
    morphology: str | None = None,
    seed: int = 0,
    model: str = "biotac",
) -> Iterator[Trial]:
    """The first ``n`` trials of a simulated rig (``tacticli.sim.biotac``, ``.cyskin``) filtered;
    ``model="sp"``: the BioTac SP (24 electrodes, what ``acquire sim biotac --model sp`` makes)."""
    import importlib
    import inspect
    import itertools

    from tacticli.sim import objects as catalogue

    try:
        mod = importlib.import_module(f"tacticli.sim.{sensor}")
        simulate = getattr(mod, f"simulate_{sensor}")
    except (ImportError, AttributeError) as exc:
        raise InputError(
            f"the simulated {sensor} rig is not available ({exc}); use --from FILE.mcap",
            field="SENSOR",
        ) from exc
    sets = catalogue.BIOTAC_OBJECT_SETS if sensor == "biotac" else catalogue.CYSKIN_OBJECT_SETS
    objs = next(iter(sets.values()))
    if obj is not None:
        objs = tuple(o for o in objs if o.name == obj)
        if not objs:
            names = ", ".join(o.name for o in next(iter(sets.values())))
            raise InputError(
                f"unknown simulated object {obj!r}; expected one of {names}", field="--object"
            )
    params = inspect.signature(simulate).parameters
    # The two rigs name their knobs differently (repeats/trials; morphologies only on CySkin).
    kwargs: dict[str, Any] = {
        "objects": objs,
        "repeats": n,
        "trials": n,
        "sessions": 1,
        "seed": seed,
    }
    if model != "biotac":
        if "model" not in params:
            raise InputError(f"the simulated {sensor} rig has no model {model!r}", field="--model")
        kwargs["model"] = model
    if morphology is not None and "morphologies" in params:
        kwargs["morphologies"] = [morphology]
    default_moves = params["movements"].default if "movements" in params else None
    if movement is not None and isinstance(default_moves, tuple | list):
        moves = [m for m in default_moves if m.id == movement]
        if not moves:
            ids = ", ".join(m.id for m in default_moves)
            raise InputError(
                f"unknown simulated movement {movement!r}; expected one of {ids}",
                field="--movement",
            )
        kwargs["movements"] = moves
    trials = simulate(**{k: v for k, v in kwargs.items() if k in params})
    if movement is not None and "movements" not in kwargs:
        trials = (t for t in trials if t.movement.id == movement)
    return itertools.islice(trials, n)


# -- a bridge that answers commands ----------------------------------------------------------
class Pools:
    """Which recorded trial answers "perform movement": an unused trial of the presented object
    under the requested pair, from a pool per (object, pair) shuffled with ``rng`` and
    reshuffled once used up (as ``replay identify``'s draws: :func:`replay_draws`).

    ``schedule`` (object names, one per presentation) says which object the world presents
    at each presentation; ``object`` presents one object throughout; a command that names its
    object (``"object"``: the host asked for it to be presented, as ``explore coopt`` does)
    overrides both. ``reuse=False``: a used-up pool refuses instead of reshuffling.
    """

    def __init__(
        self,
        trials: Sequence[Trial],
        rng: np.random.Generator,
        *,
        object: str | None = None,
        schedule: Sequence[str] | None = None,
        reuse: bool = True,
    ) -> None:
        self.trials = list(trials)
        self.reuse = reuse
        self.rng = rng
        self.object = object
        self.schedule = None if schedule is None else list(schedule)
        self.groups: dict[tuple[str, str], np.ndarray] = {}
        idx: dict[tuple[str, str], list[int]] = {}
        for i, t in enumerate(self.trials):
            idx.setdefault((t.object, t.pair), []).append(i)
        self.groups = {k: np.asarray(v) for k, v in idx.items()}
        self.left: dict[tuple[str, str], list[int]] = {}
        self.reused = 0
        if object is not None and not any(o == object for o, _ in self.groups):
            names = ", ".join(sorted({o for o, _ in self.groups}))
            raise InputError(f"no trials of object {object!r} (objects: {names})", field="--object")

    def presented(self, presentation: int) -> str | None:
        if self.schedule is not None:
            return self.schedule[presentation] if 0 <= presentation < len(self.schedule) else None
        return self.object

    def draw(self, presentation: int, pair: str, obj: str | None = None) -> Trial | str:
        """The trial to stream, or why the command is refused."""
        obj = obj or self.presented(presentation)
        if obj is None:
            return f"no object at presentation {presentation}"
        key = (obj, pair)
        if key not in self.groups:
            return f"no recorded trial of {obj} under {pair}"
        if not self.left.get(key):
            if key in self.left:
                if not self.reuse:
                    return f"no unused trial of {obj} under {pair}"
                self.reused += 1
            self.left[key] = [int(r) for r in self.rng.permutation(self.groups[key])]
        return self.trials[self.left[key].pop()]


def replay_draws(
    trials: Sequence[Trial],
    *,
    seed: int = 0,
    run: int = 0,
    phase: str = "test",
    per_object: int = 10,
    session: str | None = None,
) -> Pools:
    """Pools that draw exactly what run ``run`` of ``replay identify --seed SEED`` draws in
    ``phase`` (``test``: the validation; ``correct``: the supervised correction) on a session:
    the same presentation order (``per_object`` presentations of each object, objects sorted)
    and, for the same requested movements, the same trials. ``trials`` are the session's
    trials in recorded order (a features table of them has its rows in the same order)."""
    from tacticli.replay.common import children, spawn_seeds

    if phase not in ("test", "correct"):
        raise InputError(f"expected test or correct, got {phase!r}", field="phase")
    if session is not None:
        trials = [t for t in trials if t.session == session]
    if not trials:
        raise InputError("no trials to draw from", field="session")
    _, cor, test, _, _ = children(spawn_seeds(seed, run + 1)[run], 5)
    rng = np.random.default_rng(test if phase == "test" else cor)
    objects = sorted({t.object for t in trials})
    order = rng.permutation(np.repeat(np.arange(len(objects)), per_object))
    return Pools(trials, rng, schedule=[objects[int(o)] for o in order])


def coopt_draws(trials: Sequence[Trial], *, seed: int = 0, run: int = 0) -> Pools:
    """Pools that draw exactly what run ``run`` of ``replay coopt --seed SEED`` draws (the
    initial belief first, then one more trial per object at each iteration of a pair) on a
    table of ``trials`` (in recorded order, every object under every pair): each (object,
    pair)'s trials in the replay's order (:func:`tacticli.replay.coopt.coopt_draw_order`),
    none reused. The object comes with each command."""
    from tacticli.replay.cooptimiser import coopt_draw_order, coopt_seed

    trials = list(trials)
    if not trials:
        raise InputError("no trials to draw from", field="--from")
    pairs = sorted({t.pair for t in trials})  # a features table's order (FeatureTable.pairs)
    objects = sorted({t.object for t in trials})
    rows: dict[tuple[str, str], list[int]] = {}
    for i, t in enumerate(trials):
        rows.setdefault((t.object, t.pair), []).append(i)
    grid = [[np.asarray(rows.get((o, p), []), int) for o in objects] for p in pairs]
    pools = Pools(trials, np.random.default_rng(0), reuse=False)
    order = coopt_draw_order(grid, coopt_seed(seed, run)[0])
    for p, per in zip(pairs, order, strict=True):
        for o, perm in zip(objects, per, strict=True):
            if len(perm):
                pools.left[(o, p)] = [int(r) for r in perm[::-1]]  # draw() pops from the end
    return pools


@dataclass
class BridgeStats:
    """What a commanded emulator did: commands per code, replies per status, trials streamed."""

    commands: int = 0
    performed: int = 0
    refused: int = 0
    aborted: int = 0
    malformed: int = 0
    streamed: list[str] = field(default_factory=list)
    frames: EmulatorStats = field(default_factory=EmulatorStats)
    stopped: str = "done"

    def as_dict(self) -> dict[str, Any]:
        return {
            "commands": self.commands,
            "performed": self.performed,
            "refused": self.refused,
            "aborted": self.aborted,
            "malformed_commands": self.malformed,
            "trials_streamed": len(self.streamed),
            **{k: v for k, v in self.frames.as_dict().items() if k not in ("elapsed_s", "stopped")},
            "stopped": self.stopped,
        }


class Bridge:
    """A sensor bridge with a command channel (PROTOCOL.md, types 0x30/0x31) on a pty.

    For each "perform movement" command it replies ``accepted``, streams the trial ``pools``
    draws for the command's presentation and pair (trial-start event, frames, trial-end event)
    and replies ``done`` with ``{"trial": <recorded id>, "object": ..., "labels": {...}}`` (what
    the world presented, so a session against it can be scored); a request it
    cannot serve is ``refused`` with the reason; ``abort`` stops the movement under way
    (``failed``: aborted) and is answered ``done``; ``ping`` is answered ``done``. With
    ``commands=False`` it never replies and reads the operator's lines instead (``lines``:
    ``PAIR [PRESENTATION]`` each), as a rig without a bridge would be driven by hand or by a
    robot command; ``PAIR PRESENTATION OBJECT`` names the object too. ``taxel_offset`` is
    added to every CySkin count on the wire (see :func:`shift_taxels`).
    """

    def __init__(
        self,
        port: PtyPort,
        pools: Pools,
        *,
        speed: float = math.inf,
        faults: Faults | None = None,
        raw_spi: bool = False,
        idle_s: float = 0.0,
        gap_s: float = 0.05,
        commands: bool = True,
        lines: Any = None,
        taxel_offset: int = 0,
    ) -> None:
        self.port = port
        self.taxel_offset = taxel_offset
        self.pools = pools
        self.speed = speed
        self.faults = faults or Faults()
        self.raw_spi = raw_spi
        self.idle_s = idle_s
        self.gap_s = gap_s
        self.commands = commands
        self.lines = lines
        self.layout = Layout()
        self.parser = tsf.FrameParser()
        self.stats = BridgeStats()
        self._pending: list[tsf.Frame] = []
        self._abort: int | None = None

    # -- wire
    def _send(self, frames: Iterable[WireFrame]) -> None:
        for f in frames:
            self.port.write(f.data)

    def _reply(self, rid: int, status: int, text: str = "{}") -> None:
        self._send([self.layout.reply(rid, status, text)])

    def _poll(self, timeout: float) -> None:
        data = self.port.read(timeout)
        if data:
            self._pending += [f for f in self.parser.feed(data) if f.type == tsf.COMMAND]

    def run(self) -> BridgeStats:
        """Serve commands (or operator lines) until the reader closes the port."""
        try:
            if self.commands:
                while True:
                    self._poll(0.1)
                    while self._pending:
                        self._handle(self._pending.pop(0))
            else:
                for line in self.lines:
                    parts = line.split()
                    if not parts:
                        continue
                    pres = int(parts[1]) if len(parts) > 1 else 0
                    self._perform(None, pres, parts[0], parts[2] if len(parts) > 2 else None)
        except ReaderGone:
            self.stats.stopped = "reader closed"
        st = self.parser.stats
        self.stats.malformed += st.malformed
        return self.stats

    def _handle(self, f: tsf.Frame) -> None:
        import json

        rid, code, text = f.value
        self.stats.commands += 1
        if code == tsf.CMD_PING:
            self._reply(rid, tsf.DONE)
            return
        if code == tsf.CMD_ABORT:
            self._reply(rid, tsf.DONE)  # nothing under way: aborts end inside _perform
            return
        try:
            cmd = json.loads(text)
            mov = str(cmd["movement"])
            morph = str(cmd.get("morphology") or "none")
            pres = int(cmd.get("presentation", 0))
            obj = None if cmd.get("object") is None else str(cmd["object"])
        except (ValueError, KeyError, TypeError) as exc:
            self.stats.refused += 1
            self._reply(rid, tsf.REFUSED, f"expected JSON with a movement id ({exc})")
            return
        self._perform(rid, pres, f"{mov}@{morph}", obj)

    def _perform(
        self, rid: int | None, presentation: int, pair: str, obj: str | None = None
    ) -> None:
        import json

        if "@" not in pair:
            pair = f"{pair}@none"
        trial = self.pools.draw(presentation, pair, obj)
        if isinstance(trial, str):
            self.stats.refused += 1
            if rid is not None:
                self._reply(rid, tsf.REFUSED, trial)
            return
        if self.taxel_offset:
            trial = shift_taxels(trial, self.taxel_offset)
        try:
            frames = list(
                self.layout.trial(trial, raw_spi=self.raw_spi, idle_s=self.idle_s, gap_s=self.gap_s)
            )
        except InputError as exc:  # a trial the wire cannot carry: say so, serve the next
            self.stats.refused += 1
            if rid is not None:
                self._reply(rid, tsf.REFUSED, f"trial {trial.trial_id}: {exc}")
            return
        if rid is not None:
            self._reply(rid, tsf.ACCEPTED)
        fz = self.faults
        n = len(self.stats.streamed)
        emu = Emulator(
            self._watch(iter(frames), rid),
            self.port.write,
            speed=self.speed,
            faults=Faults(fz.junk_rate, fz.flip_rate, fz.drop_rate, fz.junk_max, fz.seed + n),
            batch_bytes=4096,
            record=False,
        )
        st = emu.run()
        if st.stopped == "reader closed":
            raise ReaderGone("the reader closed the pty", path=self.port.path)
        total = self.stats.frames
        for k in ("frames", "sent", "dropped", "flipped", "junk", "junk_bytes", "bytes"):
            setattr(total, k, getattr(total, k) + getattr(st, k))
        self.stats.streamed.append(trial.trial_id)
        if rid is None:
            self.stats.performed += 1
            return
        if self._abort is not None:
            self.stats.aborted += 1
            self._reply(rid, tsf.FAILED, "aborted")
            self._reply(self._abort, tsf.DONE)
            self._abort = None
            return
        self.stats.performed += 1
        done = {"trial": trial.trial_id, "object": trial.object, "labels": dict(trial.labels)}
        self._reply(rid, tsf.DONE, json.dumps(done))

    def _watch(self, frames: Iterator[WireFrame], rid: int | None) -> Iterator[WireFrame]:
        """The trial's frames, stopping at an abort command for this movement."""
        for i, f in enumerate(frames):
            if rid is not None and self.commands and i % 64 == 0:
                self._poll(0)
                for c in [c for c in self._pending if c.value[1] == tsf.CMD_ABORT]:
                    self._pending.remove(c)
                    self.stats.commands += 1
                    self._abort = c.value[0]
                if self._abort is not None:
                    return
            yield f
