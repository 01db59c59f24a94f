"""Protobuf message types of the MCAP store, built from descriptors at import (no generated code).

The schemas written into each file are the FileDescriptorSet of these messages, so any MCAP
reader (Foxglove, the mcap library's protobuf decoder) can decode every field without tacticli.
"""

from __future__ import annotations

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

PACKAGE = "tacticli"
_F = descriptor_pb2.FieldDescriptorProto

# message name -> [(field, number, type, repeated, comment)]
_MESSAGES: dict[str, list[tuple[str, int, int, bool]]] = {
    "CySkinFrame": [
        ("trial_id", 1, _F.TYPE_STRING, False),
        ("device_time_us", 2, _F.TYPE_UINT64, False),
        ("module", 3, _F.TYPE_UINT32, False),
        # signed: recordings published with the first frame subtracted go negative
        ("taxels", 4, _F.TYPE_SINT32, True),
    ],
    "BioTacFrame": [
        ("trial_id", 1, _F.TYPE_STRING, False),
        ("device_time_us", 2, _F.TYPE_UINT64, False),
        ("finger", 3, _F.TYPE_UINT32, False),
        ("electrodes", 4, _F.TYPE_UINT32, True),
        ("pdc", 5, _F.TYPE_UINT32, False),
        ("tac", 6, _F.TYPE_UINT32, False),
        ("tdc", 7, _F.TYPE_UINT32, False),
        ("pac", 8, _F.TYPE_UINT32, True),
    ],
    "Displacement": [
        ("trial_id", 1, _F.TYPE_STRING, False),
        ("device_time_us", 2, _F.TYPE_UINT64, False),
        ("values", 3, _F.TYPE_DOUBLE, True),
        ("unit", 4, _F.TYPE_STRING, False),
        ("effort", 5, _F.TYPE_DOUBLE, True),
    ],
}


def _build_file() -> descriptor_pb2.FileDescriptorProto:
    fdp = descriptor_pb2.FileDescriptorProto(
        name="tacticli/frames.proto", package=PACKAGE, syntax="proto3"
    )
    for name, fields in _MESSAGES.items():
        msg = fdp.message_type.add(name=name)
        for fname, number, ftype, repeated in fields:
            msg.field.add(
                name=fname,
                number=number,
                type=ftype,
                label=_F.LABEL_REPEATED if repeated else _F.LABEL_OPTIONAL,
            )
    return fdp


FILE_DESCRIPTOR = _build_file()
_POOL = descriptor_pool.DescriptorPool()
_POOL.Add(FILE_DESCRIPTOR)

CySkinFrame = message_factory.GetMessageClass(_POOL.FindMessageTypeByName("tacticli.CySkinFrame"))
BioTacFrame = message_factory.GetMessageClass(_POOL.FindMessageTypeByName("tacticli.BioTacFrame"))
Displacement = message_factory.GetMessageClass(_POOL.FindMessageTypeByName("tacticli.Displacement"))

# stream kind (first part of a stream key) -> (topic suffix, schema)
STREAM_KINDS: dict[str, tuple[str, str]] = {
    "cyskin": ("/taxels", "tacticli.CySkinFrame"),
    "biotac": ("/frame", "tacticli.BioTacFrame"),
    "robot": ("", "tacticli.Displacement"),
}

MESSAGE_CLASSES = {
    "tacticli.CySkinFrame": CySkinFrame,
    "tacticli.BioTacFrame": BioTacFrame,
    "tacticli.Displacement": Displacement,
}


def _build_bulk_file() -> descriptor_pb2.FileDescriptorProto:
    """Same messages with every field repeated: parsing the concatenation of N serialised
    frames with these yields all N frames' values in order (protobuf merges repeated fields),
    in one C call instead of N. Used only for reading; never written to files."""
    fdp = descriptor_pb2.FileDescriptorProto(
        name="tacticli/frames_bulk.proto", package=PACKAGE + ".bulk", syntax="proto3"
    )
    for name, fields in _MESSAGES.items():
        msg = fdp.message_type.add(name=name)
        for fname, number, ftype, _repeated in fields:
            msg.field.add(name=fname, number=number, type=ftype, label=_F.LABEL_REPEATED)
    return fdp


_BULK_POOL = descriptor_pool.DescriptorPool()
_BULK_POOL.Add(_build_bulk_file())
BULK_CLASSES = {
    f"tacticli.{name}": message_factory.GetMessageClass(
        _BULK_POOL.FindMessageTypeByName(f"tacticli.bulk.{name}")
    )
    for name in _MESSAGES
}


def file_descriptor_set_bytes() -> bytes:
    """The schema data stored in MCAP: a FileDescriptorSet with our one file."""
    fds = descriptor_pb2.FileDescriptorSet()
    fds.file.append(FILE_DESCRIPTOR)
    return fds.SerializeToString()


TRIAL_JSON_SCHEMA = {
    "title": "tacticli.Trial",
    "type": "object",
    "properties": {
        "event": {"enum": ["start", "end", "discard"]},
        "trial_id": {"type": "string"},
        "sensor": {"type": "string"},
        "object": {"type": "string"},
        "labels": {"type": "object"},
        "movement": {"type": "object"},
        "morphology": {"type": "object"},
        "session": {"type": "string"},
        "start_ns": {"type": "integer"},
        "end_ns": {"type": "integer"},
        "frames": {"type": "object"},
    },
    "required": ["event", "trial_id"],
}
