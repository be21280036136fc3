"""The log's message schemas: protobuf, built in Python (no protoc), one file descriptor.

Every channel of a log file carries its schema as a serialized ``FileDescriptorSet``
(MCAP schema encoding ``protobuf``), so any MCAP tool can decode the messages without
this package. Numeric arrays are packed repeated fields (float32 ``float``, zig-zag
``sint32`` where -1 occurs, ``int32``/``uint32`` otherwise); an (N, k) array is stored
row-major and flattened, its shape recoverable from the episode's N and M.

Versioning: :data:`SCHEMA_VERSION` is ``major.minor``. A minor bump only adds optional
fields (old readers ignore them, new readers see defaults in old files); anything else
bumps the major, and a reader refuses files whose major is newer than its own.

Only :mod:`recorders` imports this module.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

SCHEMA_VERSION = "1.2"
"""Version of the log format written by this package (major.minor)."""
SCHEMA_MAJOR = int(SCHEMA_VERSION.split(".")[0])

PACKAGE = "pepcrl.log"
PROTO_FILE = "pepcrl/log.proto"

_F = descriptor_pb2.FieldDescriptorProto
_SCALARS = {
    "double": _F.TYPE_DOUBLE,
    "float": _F.TYPE_FLOAT,
    "int32": _F.TYPE_INT32,
    "sint32": _F.TYPE_SINT32,
    "uint32": _F.TYPE_UINT32,
    "int64": _F.TYPE_INT64,
    "sint64": _F.TYPE_SINT64,
    "uint64": _F.TYPE_UINT64,
    "bool": _F.TYPE_BOOL,
    "string": _F.TYPE_STRING,
    "bytes": _F.TYPE_BYTES,
}

# name -> [(field name, type, repeated)]; a type not in _SCALARS names a message here.
_MESSAGES: dict[str, list[tuple[str, str, bool]]] = {
    "Capture": [
        ("step", "uint32", False),
        ("evader", "uint32", False),
        ("capturers", "uint32", True),
    ],
    "Pursuers": [
        ("lane", "sint32", True),
        ("pos", "float", True),
        ("x", "float", True),
        ("y", "float", True),
        ("speed", "float", True),
        ("angle", "float", True),
        ("action", "sint32", True),
        ("reward", "float", True),
        ("target", "sint32", True),
        ("distance", "float", True),
    ],
    "Evaders": [
        ("lane", "sint32", True),
        ("pos", "float", True),
        ("x", "float", True),
        ("y", "float", True),
        ("speed", "float", True),
        ("angle", "float", True),
        ("captured", "bool", True),
    ],
    "EpisodeMeta": [
        ("schema_version", "string", False),
        ("run_id", "string", False),
        ("episode_id", "uint32", False),
        ("seed", "int64", False),
        ("map_name", "string", False),
        ("map_sha256", "string", False),
        ("scenario", "string", False),
        ("n_pursuers", "uint32", False),
        ("n_evaders", "uint32", False),
        ("algo", "string", False),
        ("kind", "string", False),
        ("epoch", "sint32", False),
        ("detail", "string", False),
        ("sim_config_json", "string", False),
        ("extra_json", "string", False),
    ],
    "Step": [
        ("episode_id", "uint32", False),
        ("step", "uint32", False),
        ("sim_time", "double", False),
        ("pursuers", "Pursuers", False),
        ("evaders", "Evaders", False),
        ("bv", "int32", True),
        ("captures", "Capture", True),
        ("teleports", "uint32", False),
        ("agent_teleports", "uint32", False),
        ("terminated", "bool", False),
        ("truncated", "bool", False),
    ],
    "Background": [
        ("episode_id", "uint32", False),
        ("step", "uint32", False),
        ("x", "float", True),
        ("y", "float", True),
    ],
    "PolicyOutput": [
        ("episode_id", "uint32", False),
        ("step", "uint32", False),
        ("q_values", "float", True),
        ("q_columns", "uint32", False),
        ("attention", "float", True),
        ("attention_columns", "uint32", False),
        ("feature", "float", True),
        # 1.2: the baselines' per-step outputs: action probabilities (N x A, row-major)
        # of an actor, and each pursuer's value estimate (N,) of a critic
        ("action_probs", "float", True),
        ("action_probs_columns", "uint32", False),
        ("values", "float", True),
    ],
    "EpisodeSummary": [
        ("episode_id", "uint32", False),
        ("steps", "uint32", False),
        ("success", "bool", False),
        ("captures", "Capture", True),
        ("reward_per_agent", "float", True),
        ("teleports", "uint32", False),
        ("agent_teleports", "uint32", False),
        ("wall_time_s", "double", False),
        # 1.2: jams and collisions (0 and empty in older files)
        ("pursuer_still_steps", "uint32", True),
        ("evader_still_steps", "uint32", True),
        ("collisions", "uint32", False),
        ("agent_collisions", "uint32", False),
        ("background_unjams", "uint32", False),
        ("sumo_warnings", "uint32", False),
    ],
    "EpisodeAborted": [
        ("episode_id", "uint32", False),
        ("frames_written", "uint32", False),
        ("reason", "string", False),
    ],
    "LearnerUpdate": [
        ("update", "uint64", False),
        ("epoch", "sint32", False),
        ("agent", "uint32", False),
        ("pn_scores", "float", True),
        ("sampling_probs", "float", True),
        ("chosen_ids", "int64", True),
        ("beta", "double", False),
        ("is_weights", "float", True),
        ("dqn_loss", "double", False),
        ("epsilon", "double", False),
        # 1.1: the W_g target-selection loss, mean over the update (0 when not trained)
        ("target_loss", "double", False),
        # 1.2: the baselines' other losses: an actor's (policy) loss, the policy entropy,
        # and any further named per-agent figures of the update (loss_names[i] is
        # loss_values[i]'s name, e.g. 'clip_fraction', 'approx_kl', 'q_tot')
        ("actor_loss", "double", False),
        ("entropy", "double", False),
        ("loss_names", "string", True),
        ("loss_values", "float", True),
    ],
    "PNUpdate": [
        ("update", "uint64", False),
        ("epoch", "sint32", False),
        ("delta_r", "float", True),
        ("pn_loss", "double", False),
    ],
    "Checkpoint": [
        ("epoch", "sint32", False),
        ("agent", "sint32", False),
        ("sha256", "string", False),
        ("path", "string", False),
    ],
}

TOPICS: dict[str, str] = {
    "/episode/meta": "EpisodeMeta",
    "/episode/step": "Step",
    "/episode/background": "Background",
    "/episode/policy": "PolicyOutput",
    "/episode/summary": "EpisodeSummary",
    "/episode/aborted": "EpisodeAborted",
    "/learner/update": "LearnerUpdate",
    "/learner/pn": "PNUpdate",
    "/learner/checkpoint": "Checkpoint",
}
"""Every channel of a log file and the message it carries (in channel-id order)."""

METADATA_NAME = "pepcrl.log"
"""Name of the MCAP metadata record that marks a file as ours (holds schema_version)."""
NET_ATTACHMENT = "net.xml"
NET_MEDIA_TYPE = "application/xml"


def _file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    fd = descriptor_pb2.FileDescriptorProto(name=PROTO_FILE, package=PACKAGE, syntax="proto3")
    for name, fields in _MESSAGES.items():
        msg = fd.message_type.add(name=name)
        for number, (fname, ftype, repeated) in enumerate(fields, start=1):
            f = msg.field.add(name=fname, number=number)
            f.label = _F.LABEL_REPEATED if repeated else _F.LABEL_OPTIONAL
            if ftype in _SCALARS:
                f.type = _SCALARS[ftype]
            else:
                f.type = _F.TYPE_MESSAGE
                f.type_name = f".{PACKAGE}.{ftype}"
    return fd


FILE_DESCRIPTOR = _file_descriptor()
_POOL = descriptor_pool.DescriptorPool()
_POOL.Add(FILE_DESCRIPTOR)

SCHEMA_DATA: bytes = descriptor_pb2.FileDescriptorSet(file=[FILE_DESCRIPTOR]).SerializeToString(
    deterministic=True
)
"""The FileDescriptorSet stored as the schema of every channel (it holds all messages)."""

MESSAGES: dict[str, Any] = {
    name: message_factory.GetMessageClass(_POOL.FindMessageTypeByName(f"{PACKAGE}.{name}"))
    for name in _MESSAGES
}
"""Message classes by short name."""


_SMALL = [bytes([b]) for b in range(0x80)]


def _varint(value: int) -> bytes:
    if value < 0x80:
        return _SMALL[value]
    out = bytearray()
    while True:
        byte = value & 0x7F
        value >>= 7
        if value:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def length_header(field_number: int, length: int) -> bytes:
    """The tag and length of a length-delimited field of ``length`` bytes."""
    return _varint(field_number << 3 | 2) + _varint(length)


def _packed_float(field_number: int, values: np.ndarray) -> bytes:
    if values.size == 0:
        return b""
    data = np.ascontiguousarray(values, dtype="<f4").tobytes()
    return length_header(field_number, len(data)) + data


def capture_messages(captures: Any) -> list[Any]:
    """``Capture`` messages of :class:`pepcrl_tools.sim.types.Capture` records."""
    cls = MESSAGES["Capture"]
    return [
        cls(step=int(c.step), evader=int(c.evader), capturers=[int(p) for p in c.capturers])
        for c in captures
    ]


def packed_floats(message: str, field: str, values: Any) -> bytes:
    """The wire bytes of repeated float ``field`` of ``message`` holding ``values``.

    Appended to a serialized message they set that field (protobuf parsers accept fields
    in any order), so big arrays skip Python lists entirely."""
    number = MESSAGES[message].DESCRIPTOR.fields_by_name[field].number
    return _packed_float(number, np.asarray(values, dtype=np.float32).ravel())


def encode_background(episode_id: int, step: int, xy: np.ndarray) -> bytes:
    """A serialized ``Background`` message, written directly: the bulk of a step's data
    as two packed float fields, without building Python lists. Gives exactly the bytes
    protobuf's own serializer gives (a test holds it to that). Kept by the figure:
    6.6 us per 240-vehicle frame against upb's 37.2 (``bench record --codec``)."""
    xy = np.asarray(xy, dtype=np.float32).reshape(-1, 2)
    head = b""
    if episode_id:
        head += b"\x08" + _varint(int(episode_id))
    if step:
        head += b"\x10" + _varint(int(step))
    return head + _packed_float(3, xy[:, 0]) + _packed_float(4, xy[:, 1])


def full_name(short: str) -> str:
    return f"{PACKAGE}.{short}"


def parse_version(text: str) -> tuple[int, int]:
    """``"1.2"`` -> ``(1, 2)``; raises ValueError on anything else."""
    major, minor = text.strip().split(".")
    return int(major), int(minor)
