"""The shipped schema files are the schemas tacticli writes (compiled by protoc, not by us)."""

from __future__ import annotations

import json
from importlib import resources

from google.protobuf import descriptor_pb2
from grpc_tools import protoc

from tacticli.store import schemas


def _compiled(tmp_path) -> descriptor_pb2.FileDescriptorProto:
    root = resources.files("tacticli") / "schemas"
    out = tmp_path / "fds.bin"
    rc = protoc.main(
        [
            "protoc",
            f"--proto_path={root}",
            f"--descriptor_set_out={out}",
            str(root / "frames.proto"),
        ]
    )
    assert rc == 0
    fds = descriptor_pb2.FileDescriptorSet.FromString(out.read_bytes())
    (fdp,) = fds.file
    return fdp


def test_frames_proto_compiles_to_the_runtime_descriptors(tmp_path):
    compiled = _compiled(tmp_path)
    runtime = schemas.FILE_DESCRIPTOR
    assert (compiled.package, compiled.syntax) == (runtime.package, runtime.syntax)

    def fields(fdp):
        return {
            m.name: [(f.name, f.number, f.type, f.label) for f in m.field] for m in fdp.message_type
        }

    assert fields(compiled) == fields(runtime)


def test_every_stream_schema_is_in_the_proto_file(tmp_path):
    names = {f"tacticli.{m.name}" for m in _compiled(tmp_path).message_type}
    assert names == set(schemas.MESSAGE_CLASSES) == {s for _, s in schemas.STREAM_KINDS.values()}


def test_trial_json_schema_file_is_the_one_written():
    text = (resources.files("tacticli") / "schemas" / "trial.schema.json").read_text()
    assert json.loads(text) == schemas.TRIAL_JSON_SCHEMA
