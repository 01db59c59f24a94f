"""Writing sessions to MCAP (DESIGN §4): protobuf frames, a JSON trial channel, zstd chunks.

Two ways in: ``write_session(path, trials)`` for whole trials (importers, simulators), and the
streaming ``SessionWriter.begin_trial / write_frame / end_trial`` for live acquisition, where
``flush()`` about once a second bounds what a crash can lose to the open chunk.
"""

from __future__ import annotations

import contextlib
import functools
import json
import os
import struct
from collections.abc import Iterable, Mapping
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO

import numpy as np
from mcap.writer import CompressionType, Writer

from tacticli import __version__
from tacticli.errors import InputError, OutputError, StoreError
from tacticli.fileio import TempFile, _interrupts_held, check_output, output_error
from tacticli.records import BIOTAC_CHANNELS, Stream, Trial, dumps
from tacticli.store import batch, bulk, schemas

CHUNK_SIZE = 256 * 1024
TRIAL_TOPIC = "/tacticli/trial"
SESSION_METADATA = "tacticli.session"
CHANNEL_METADATA = "tacticli.channel"
PROFILE = "tacticli"
# below this many frames a trial is written message by message: numpy's fixed cost per call
# outweighs the Python work it saves (Scimeca's trials have 4 frames, PHAC's 3,000)
_BULK_MIN_FRAMES = 48
# ``write_trials`` serialises runs of trials below this many frames together (store.batch),
# up to about _BATCH_FRAMES frames a run
_BATCH_MAX_FRAMES = 1024
_BATCH_FRAMES = 1 << 16


def topic_for(stream: str) -> tuple[str, str]:
    """MCAP topic and schema name for a trial stream key (``cyskin/0``, ``biotac/F0``, ...)."""
    kind = stream.split("/", 1)[0]
    if kind in schemas.STREAM_KINDS:
        suffix, schema = schemas.STREAM_KINDS[kind]
        return f"/{stream}{suffix}", schema
    raise InputError(
        "expected a stream named cyskin/<module>, biotac/<finger> or robot/<name>", field=stream
    )


@functools.lru_cache(maxsize=256)
def _index_of(stream: str) -> int:
    tail = stream.rsplit("/", 1)[-1]
    digits = "".join(ch for ch in tail if ch.isdigit())
    return int(digits) if digits else 0


class _Output:
    """The MCAP writer's file: an ``OSError`` (disk full, I/O error) becomes a one-line
    ``OutputError`` naming the file the user asked for."""

    def __init__(self, tmp: TempFile, target: Path):
        self.tmp, self.target = tmp, target
        self.raw: BinaryIO = open(tmp.fd, "wb")  # noqa: SIM115 - closed by commit or discard

    def write(self, data: bytes) -> int:
        try:
            return self.raw.write(data)
        except OSError as exc:
            raise output_error(exc, self.target) from None

    def tell(self) -> int:
        return self.raw.tell()

    def flush(self) -> None:
        try:
            self.raw.flush()
            os.fsync(self.raw.fileno())
        except OSError as exc:
            raise output_error(exc, self.target) from None


class SessionWriter:
    """Writes one MCAP file of trials; use as a context manager.

    ``metadata`` goes into the ``tacticli.session`` metadata record (sensor, rates, source, ...).

    The file is written as ``<name>.<hex>.partial`` beside ``path`` (``partial_path``) and renamed
    onto ``path`` only when finished, so ``path`` always holds a previous file or a finished new
    one. After a crash the partial file is recoverable (``tacticli recover``). ``on_error`` says
    what an exception inside the ``with`` block does: ``"finish"`` (live acquisition: what was
    recorded, Ctrl-C included, is finished and renamed onto ``path``) or ``"discard"`` (a batch
    job: the partial file is removed and ``path`` stays as it was).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        metadata: Mapping[str, Any] | None = None,
        chunk_size: int = CHUNK_SIZE,
        on_error: str = "finish",
    ) -> None:
        if on_error not in ("finish", "discard"):
            raise ValueError(f"on_error must be 'finish' or 'discard', not {on_error!r}")
        self.path = check_output(path)
        self.on_error = on_error
        self._closed = True
        tmp: TempFile | None = None
        try:
            # Ctrl-C held back until the partial file is owned (a Ctrl-C just after it is
            # made would leave it behind with nobody to remove it); raised below, not lost
            with _interrupts_held():
                try:
                    tmp = self._tmp = TempFile(self.path, suffix=".partial")
                except OSError as exc:
                    raise output_error(exc, self.path) from None
                self.partial_path = Path(tmp.path)
                self._fh = _Output(tmp, self.path)
            self._start(metadata, chunk_size)
        except BaseException:
            if tmp is not None:
                tmp.discard(self._fh.raw if hasattr(self, "_fh") else None)
            raise
        self._closed = False

    def _start(self, metadata: Mapping[str, Any] | None, chunk_size: int) -> None:
        self._mcap = Writer(
            self._fh,
            chunk_size=chunk_size,
            compression=CompressionType.ZSTD,
            enable_crcs=True,
            enable_data_crcs=True,
        )
        bulk.reuse_compressor(self._mcap)
        self._mcap.start(profile=PROFILE, library=f"tacticli {__version__}")
        meta = {"software": f"tacticli {__version__}", **(metadata or {})}
        self._mcap.add_metadata(
            SESSION_METADATA,
            {k: v if isinstance(v, str) else json.dumps(v) for k, v in meta.items()},
        )
        self._schema_ids: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._trial_channel = self._channel(
            TRIAL_TOPIC, "jsonschema", "tacticli.Trial", json.dumps(schemas.TRIAL_JSON_SCHEMA)
        )
        self._open: dict[str, Any] | None = None
        self._counts: dict[str, int] = {}
        self._partial: dict[str, list[str]] = {}
        self._seq = 0
        self._bulk_ok = True
        self.n_trials = 0

    # -- channels -------------------------------------------------------------------------
    def _channel(self, topic: str, schema_encoding: str, schema_name: str, data: str = "") -> int:
        if topic in self._channels:
            return self._channels[topic]
        if schema_name not in self._schema_ids:
            payload = (
                schemas.file_descriptor_set_bytes()
                if schema_encoding == "protobuf"
                else data.encode()
            )
            self._schema_ids[schema_name] = self._mcap.register_schema(
                schema_name, schema_encoding, payload
            )
        encoding = "protobuf" if schema_encoding == "protobuf" else "json"
        cid = self._mcap.register_channel(topic, encoding, self._schema_ids[schema_name])
        self._channels[topic] = cid
        # Outside any chunk: lets a reader rebuild the channel table if the chunk holding the
        # channel record is lost.
        self._mcap.add_metadata(
            CHANNEL_METADATA,
            {"id": str(cid), "topic": topic, "schema": schema_name, "encoding": encoding},
        )
        return cid

    def _stream_channel(self, stream: str) -> tuple[int, str]:
        topic, schema = topic_for(stream)
        return self._channel(topic, "protobuf", schema), schema

    # -- streaming API -----------------------------------------------------------------------
    def begin_trial(self, trial: Trial) -> None:
        """Open a trial (its ``streams`` are ignored; frames follow through ``write_frame``)."""
        if self._open is not None:
            raise StoreError(f"trial {self._open['trial_id']} is still open", path=self.path)
        header = {"event": "start", **trial.header()}
        self._open = header
        self._counts = {}
        self._partial = {}
        self._message(self._trial_channel, trial.start_ns, trial.start_ns, dumps(header).encode())

    def write_frame(
        self,
        stream: str,
        t_ns: int,
        fields: Mapping[str, Any],
        device_t_ns: int | None = None,
    ) -> None:
        """Write one frame of an open trial; ``fields`` as in ``Stream.fields`` for one row."""
        if self._open is None:
            raise StoreError("write_frame outside a trial", path=self.path)
        cid, schema = self._stream_channel(stream)
        dev = t_ns if device_t_ns is None else device_t_ns
        msg = _encode(schema, stream, self._open["trial_id"], dev, fields)
        self._message(cid, t_ns, dev, msg)
        if stream not in self._counts:
            self._note_channels(stream, schema, fields)
        self._counts[stream] = self._counts.get(stream, 0) + 1

    def _note_channels(self, stream: str, schema: str, fields: Mapping[str, Any]) -> None:
        """A BioTac stream with only some channels (a BioTac SP log of electrodes only) says
        which in the trial's end record, so readers do not mistake absent channels for zeros."""
        if schema == "tacticli.BioTacFrame":
            have = [c for c in BIOTAC_CHANNELS if c in fields]
            if len(have) < len(BIOTAC_CHANNELS):
                if not have:
                    raise InputError(
                        f"a BioTac frame needs one of {', '.join(BIOTAC_CHANNELS)}", field=stream
                    )
                self._partial[stream] = have

    def end_trial(
        self, end_ns: int | None = None, *, discarded: bool = False, complete: bool = True
    ) -> None:
        """Close the open trial; a ``discarded`` one (an operator's redo) stays in the file
        but readers skip it; one not ``complete`` (cut short: the port closed, a movement
        timed out) is read back flagged ``complete=False``."""
        if self._open is None:
            raise StoreError("end_trial without an open trial", path=self.path)
        end = self._open["start_ns"] if end_ns is None else int(end_ns)
        footer = {
            "event": "end",
            "trial_id": self._open["trial_id"],
            "end_ns": end,
            "frames": dict(self._counts),
            **({"channels": dict(self._partial)} if self._partial else {}),
            **({"discarded": True} if discarded else {}),
            **({} if complete else {"complete": False}),
        }
        self._message(self._trial_channel, end, end, dumps(footer).encode())
        self._open = None
        self.n_trials += 1

    def discard_trial(self, trial_id: str, t_ns: int) -> None:
        """Mark the trial that just ended as discarded (an operator's redo): it stays in the
        file, readers skip it. Only the last ended trial can be discarded."""
        if self._open is not None:
            raise StoreError("discard_trial while a trial is open", path=self.path)
        ev = {"event": "discard", "trial_id": trial_id}
        self._message(self._trial_channel, t_ns, t_ns, dumps(ev).encode())

    def write_record(
        self, topic: str, schema_name: str, schema: Mapping[str, Any], t_ns: int, doc: Any
    ) -> None:
        """One JSON message (jsonschema ``schema``) on ``topic``, outside or inside a trial;
        readers return these in ``ReadReport.records`` (e.g. ``/tacticli/decision``)."""
        cid = self._channel(topic, "jsonschema", schema_name, json.dumps(schema))
        self._message(cid, int(t_ns), int(t_ns), dumps(doc).encode())

    def _message(self, cid: int, log_time: int, publish_time: int, data: bytes) -> None:
        self._seq += 1
        self._mcap.add_message(
            cid,
            log_time=int(log_time),
            publish_time=int(publish_time),
            data=data,
            sequence=self._seq & 0xFFFFFFFF,
        )

    # -- whole trials -------------------------------------------------------------------------
    def write_trial(self, trial: Trial) -> None:
        """Write a whole trial: its start record, every frame in time order, its end record."""
        self.begin_trial(trial)
        end = trial.start_ns
        names = list(trial.streams)
        t_all = np.concatenate([np.asarray(trial.streams[n].t_ns, np.int64) for n in names] or [[]])
        which = np.concatenate(
            [np.full(len(trial.streams[n]), k) for k, n in enumerate(names)] or [[]]
        )
        row = np.concatenate([np.arange(len(trial.streams[n])) for n in names] or [[]])
        order = np.lexsort((row, which, t_all))
        cids = [self._stream_channel(n)[0] for n in names]
        for name, st in trial.streams.items():
            self._note_channels(name, topic_for(name)[1], st.fields)
        if self._write_bulk(trial, names, cids, t_all, which, row, order):
            end = max(end, int(t_all.max())) if len(t_all) else end
            self._counts = {name: len(s) for name, s in trial.streams.items()}
            self.end_trial(end)
            return
        encoders = [_row_encoder(n, trial.streams[n]) for n in names]
        devs = [
            (
                np.asarray(s.device_t_ns) if s.device_t_ns is not None else np.asarray(s.t_ns)
            ).tolist()
            for s in (trial.streams[n] for n in names)
        ]
        for t, k, i in zip(
            t_all[order].tolist(), which[order].tolist(), row[order].tolist(), strict=True
        ):
            dev = devs[k][i]
            self._message(cids[k], t, dev, encoders[k](trial.trial_id, dev, i))
            end = max(end, t)
        self._counts = {name: len(s) for name, s in trial.streams.items()}
        self.end_trial(end)

    def write_trials(self, trials: Iterable[Trial]) -> None:
        """``write_trial`` for each trial in turn, the same bytes; runs of short trials with
        the same streams (Scimeca's 2,160 trials of 4 frames) are serialised together
        (``store.batch``) instead of message by message. A trial the iterable has handed
        over is written before an error it raises reaches the caller."""
        run: list[Trial] = []
        frames, sig = 0, None
        it = iter(trials)
        while True:
            try:
                trial = next(it)
            except StopIteration:
                break
            except BaseException:
                self._write_run(run)
                raise
            n = sum(len(s) for s in trial.streams.values())
            s = None
            # a stream without its channel yet registers it trial by trial, in place
            if (
                self._bulk_ok
                and self._open is None
                and n < _BATCH_MAX_FRAMES
                and all(topic_for(name)[0] in self._channels for name in trial.streams)
            ):
                s = batch.signature(trial)
            if s is None or s != sig or frames + n > _BATCH_FRAMES:
                self._write_run(run)
                run, frames, sig = [], 0, s
            if s is None:
                self.write_trial(trial)
                continue
            run.append(trial)
            frames += n
        self._write_run(run)

    def _write_run(self, run: list[Trial]) -> None:
        """Trials of one ``batch.signature`` written at once, or one by one when the fast
        path does not take them."""
        got = None
        if len(run) > 1:
            names = list(run[0].streams)
            try:
                got = batch.serialise(
                    run,
                    [topic_for(n)[1] for n in names],
                    [_index_of(n) for n in names],
                    [self._channels[topic_for(n)[0]] for n in names],
                    self._trial_channel,
                    self._seq,
                )
            except (TypeError, ValueError, OverflowError, struct.error):
                got = None  # written one by one below, which raises what it raises there
        if got is not None:
            data, sizes, channel, log = got
            if bulk.add_records(self._mcap, data, sizes, channel, log):
                self._seq += len(sizes)
                self.n_trials += len(run)
                last = run[-1]
                self._counts = {name: len(s) for name, s in last.streams.items()}
                self._partial = {}
                return
            self._bulk_ok = False
        for trial in run:
            self.write_trial(trial)

    def _write_bulk(
        self,
        trial: Trial,
        names: list[str],
        cids: list[int],
        t_all: np.ndarray,
        which: np.ndarray,
        row: np.ndarray,
        order: np.ndarray,
    ) -> bool:
        """All frames of a trial serialised in numpy and added chunk by chunk (the same bytes
        as message by message, ten times faster); False, having written nothing, for input
        the fast path does not take."""
        streams = [trial.streams[n] for n in names]
        devs = [np.asarray(s.device_t_ns if s.device_t_ns is not None else s.t_ns) for s in streams]
        if len(t_all) < _BULK_MIN_FRAMES or not self._bulk_ok:
            return False
        if any(d.dtype.kind not in "iu" or d.ndim != 1 for d in devs):
            return False
        if t_all.dtype.kind not in "iu" or (len(t_all) and t_all.min() < 0):
            return False
        if any(len(d) and d.min() < 0 for d in devs):
            return False
        got = bulk.trial_payloads(
            [topic_for(n)[1] for n in names],
            trial.trial_id,
            [_index_of(n) for n in names],
            [d.astype(np.int64) for d in devs],
            [s.fields for s in streams],
        )
        if got is None:
            return False
        k = which[order].astype(np.intp)
        if not len(k):
            return True
        seq = (self._seq + 1 + np.arange(len(k), dtype=np.int64)) & 0xFFFFFFFF
        channel = np.asarray(cids)[k]
        log = t_all[order]
        dev_all = np.concatenate(devs).astype(np.int64)[order]
        data, rec = bulk.records(got, order, channel, seq, log, dev_all)
        if not bulk.add_records(self._mcap, data, rec, channel, log):
            self._bulk_ok = False
            return False
        self._seq += len(k)
        return True

    def flush(self) -> None:
        """Close the open chunk and push it to disk (bounds what a crash can lose)."""
        self._mcap.flush()
        self._fh.flush()

    def close(self) -> None:
        """Finish the file (summary, indexes, footer) and rename it onto ``path``. An open
        trial is ended first. If that fails (disk full), a ``"discard"`` writer removes the
        partial file; a ``"finish"`` one keeps it for ``tacticli recover`` and says so."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._open is not None:
                self.end_trial()
            self._mcap.finish()
            self._tmp.commit(self._fh.raw)
        except BaseException as exc:
            if self.on_error == "discard":
                self._tmp.discard(self._fh.raw)
            else:
                with contextlib.suppress(OSError):
                    self._fh.raw.close()
            if isinstance(exc, OSError):
                exc = output_error(exc, self.path)
            if not isinstance(exc, OutputError):
                raise
            if self.on_error == "finish":
                exc = OutputError(
                    f"{exc.reason}; what was recorded is in {self.partial_path} (tacticli recover)",
                    path=self.path,
                )
            raise exc from None

    def abort(self) -> None:
        """Stop without finishing. A ``"discard"`` writer removes its partial file. Otherwise
        what was flushed stays readable through recovery: the unfinished file takes ``path``'s
        name if nothing was there, and stays at ``partial_path`` rather than replace a file."""
        if self._closed:
            return
        self._closed = True
        if self.on_error == "discard":
            self._tmp.discard(self._fh.raw)
            return
        with contextlib.suppress(OSError):
            self._fh.raw.close()
        if not self.path.exists():
            with contextlib.suppress(OSError):
                os.link(self.partial_path, self.path)  # fails, not replaces, if one appeared
                os.unlink(self.partial_path)

    def __enter__(self) -> SessionWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is not None and self.on_error == "discard":
            self.abort()
        else:
            # live acquisition finishes even on errors and Ctrl-C: every trial recorded so far
            # must stay readable
            self.close()


def _ints(v: Any) -> list[int]:
    """A row as a list of Python ints without a per-element Python loop where possible."""
    if isinstance(v, list):
        return v
    return np.asarray(v).astype(np.int64, copy=False).tolist()


def _encode(schema: str, stream: str, trial_id: str, dev_ns: int, f: Mapping[str, Any]) -> bytes:
    dev_us = int(dev_ns) // 1000
    idx = _index_of(stream)
    if schema == "tacticli.BioTacFrame":
        return schemas.BioTacFrame(
            trial_id=trial_id,
            device_time_us=dev_us,
            finger=idx,
            electrodes=_ints(f.get("electrodes", [])),
            pdc=int(f.get("pdc", 0)),
            tac=int(f.get("tac", 0)),
            tdc=int(f.get("tdc", 0)),
            pac=_ints(f.get("pac", [])),
        ).SerializeToString()
    if schema == "tacticli.CySkinFrame":
        return schemas.CySkinFrame(
            trial_id=trial_id,
            device_time_us=dev_us,
            module=idx,
            taxels=_ints(f["taxels"]),
        ).SerializeToString()
    unit, values = _disp_field(f)
    effort = f.get("effort")
    return schemas.Displacement(
        trial_id=trial_id,
        device_time_us=dev_us,
        values=np.atleast_1d(np.asarray(values, np.float64)).tolist(),
        unit=unit,
        effort=[] if effort is None else np.atleast_1d(np.asarray(effort, np.float64)).tolist(),
    ).SerializeToString()


def _disp_field(f: Mapping[str, Any]) -> tuple[str, Any]:
    for key, value in f.items():
        if key.startswith("disp_"):
            return key[len("disp_") :], value
    raise InputError("expected a field named disp_<unit>, e.g. disp_mm", field=",".join(f))


def _row_encoder(name: str, stream: Stream):
    """Per-stream encoder of row i with the arrays converted to Python lists once."""
    _, schema = topic_for(name)
    cols = {
        k: (
            np.asarray(v).astype(np.int64) if np.asarray(v).dtype.kind in "iub" else np.asarray(v)
        ).tolist()
        for k, v in stream.fields.items()
    }

    def encode(trial_id: str, dev_ns: int, i: int) -> bytes:
        return _encode(schema, name, trial_id, dev_ns, {k: v[i] for k, v in cols.items()})

    return encode


def write_session(
    path: str | os.PathLike[str],
    trials: Iterable[Trial],
    *,
    metadata: Mapping[str, Any] | None = None,
) -> int:
    """Write trials into one MCAP file; returns the number of trials written."""
    with SessionWriter(path, metadata=metadata, on_error="discard") as w:
        w.write_trials(trials)
        return w.n_trials
