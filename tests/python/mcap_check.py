#!/usr/bin/env python3
"""Reads an MCAP recording of hil-server with the Python `mcap` library (tests/tests/interop.rs).

    mcap_check.py FILE.mcap

Lists every channel with its schema (name and encoding), counts the messages of each by reading them all
(file order), and checks each message: `json` channels must hold a JSON document, `protobuf` channels a
message of their schema (decoded with python `protobuf` from the FileDescriptorSet the file holds), `mavlink`
channels one whole MAVLink frame (v1 or v2, length as its header says), sequence numbers must run 1, 2, 3, …
per channel and log times must not go backwards. Also counts the raw frames of each `mavlink` channel per
message id, the FrameTransforms of `/tf` per child frame (with its parent), the `/scene` entities by id,
reads the metadata records, and reports the file's own summary statistics, to compare with the counts read.
The last line printed is `RESULT {json}`, which the Rust test parses.
"""

import json
import sys
from collections import Counter

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader

MAVLINK_V1, MAVLINK_V2 = 0xFE, 0xFD


def mavlink_frame_ok(data):
    """Whether `data` is exactly one MAVLink frame, by its start byte and length field."""
    if len(data) < 8:
        return False
    if data[0] == MAVLINK_V2:
        signed = data[2] & 0x01
        return len(data) == 12 + data[1] + (13 if signed else 0)
    if data[0] == MAVLINK_V1:
        return len(data) == 8 + data[1]
    return False


def mavlink_msg_id(data):
    """The message id of a whole MAVLink frame (v2: 24 bits after the header; v1: one byte)."""
    if data[0] == MAVLINK_V2:
        return data[7] | data[8] << 8 | data[9] << 16
    return data[5]


class ProtobufSchemas:
    """Message classes built from the file's protobuf schemas (FileDescriptorSets), by schema id."""

    def __init__(self):
        self.pool = descriptor_pool.DescriptorPool()
        self.classes = {}

    def decode(self, schema, data):
        if schema.id not in self.classes:
            for file in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
                try:
                    self.pool.Add(file)
                except TypeError:
                    pass  # already there (a shared dependency)
            descriptor = self.pool.FindMessageTypeByName(schema.name)
            self.classes[schema.id] = message_factory.GetMessageClass(descriptor)
        return self.classes[schema.id].FromString(data)


def main():
    path = sys.argv[1]
    counts = Counter()
    frame_ids = {}
    problems = Counter()
    examples = []
    last_sequence = {}
    last_log_time = {}
    protobuf = ProtobufSchemas()
    transforms = {}
    entities = Counter()
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        channels = summary.channels if summary else {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            topic = channel.topic
            counts[topic] += 1
            if channel.message_encoding == "json":
                try:
                    json.loads(message.data)
                except ValueError as e:
                    problems["json"] += 1
                    examples.append(f"{topic}: not JSON: {e}")
            elif channel.message_encoding == "protobuf":
                try:
                    decoded = protobuf.decode(schema, message.data)
                except Exception as e:  # noqa: BLE001  (any decoding failure is a problem to report)
                    problems["protobuf"] += 1
                    examples.append(f"{topic}: not a {schema.name}: {e}")
                else:
                    if schema.name == "foxglove.FrameTransforms":
                        for t in decoded.transforms:
                            seen = transforms.setdefault(t.child_frame_id, {"parent": t.parent_frame_id, "count": 0})
                            seen["count"] += 1
                    elif schema.name == "foxglove.SceneUpdate":
                        for entity in decoded.entities:
                            entities[entity.id] += 1
            elif channel.message_encoding == "mavlink":
                if not mavlink_frame_ok(message.data):
                    problems["mavlink"] += 1
                    examples.append(f"{topic}: not one MAVLink frame: {bytes(message.data[:16]).hex()}")
                else:
                    frame_ids.setdefault(topic, Counter())[str(mavlink_msg_id(message.data))] += 1
            else:
                problems["encoding"] += 1
                examples.append(f"{topic}: unexpected encoding {channel.message_encoding}")
            expected = last_sequence.get(channel.id, 0) + 1
            if message.sequence != expected:
                problems["sequence"] += 1
                examples.append(f"{topic}: sequence {message.sequence}, expected {expected}")
            last_sequence[channel.id] = message.sequence
            if message.log_time < last_log_time.get(channel.id, 0):
                problems["log_time"] += 1
                examples.append(f"{topic}: log time went back to {message.log_time}")
            last_log_time[channel.id] = message.log_time
        f.seek(0)
        metadata = {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}
    statistics = summary.statistics if summary else None
    out = {
        "profile": header.profile,
        "library": header.library,
        "channels": [
            {
                "id": c.id,
                "topic": c.topic,
                "message_encoding": c.message_encoding,
                "schema": summary.schemas[c.schema_id].name if c.schema_id in summary.schemas else None,
                "schema_encoding": (
                    summary.schemas[c.schema_id].encoding if c.schema_id in summary.schemas else None
                ),
            }
            for c in sorted(channels.values(), key=lambda c: c.id)
        ],
        "counts": dict(sorted(counts.items())),
        "frame_ids": {topic: dict(sorted(ids.items())) for topic, ids in sorted(frame_ids.items())},
        "messages": sum(counts.values()),
        "metadata": metadata,
        "transforms": dict(sorted(transforms.items())),
        "entities": dict(sorted(entities.items())),
        "statistics": (
            {
                "message_count": statistics.message_count,
                "channel_count": statistics.channel_count,
                "channel_message_counts": {
                    channels[i].topic: n for i, n in sorted(statistics.channel_message_counts.items())
                },
            }
            if statistics
            else None
        ),
        "problems": dict(problems),
        "examples": examples[:10],
    }
    print(
        f"mcap: {out['messages']} messages read on {len(out['channels'])} channels, "
        f"{sum(problems.values())} problems",
        flush=True,
    )
    print("RESULT " + json.dumps(out), flush=True)


if __name__ == "__main__":
    main()
