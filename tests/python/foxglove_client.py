#!/usr/bin/env python3
"""An independent Foxglove WebSocket viewer of hil-server's live view (tests/tests/foxglove.rs, benchmarks).

    foxglove_client.py watch --url ws://127.0.0.1:P [--until-altitude-m 0.8] [--until-hold] [--give-up-s 120]
        Connects with subprotocol `foxglove.sdk.v1` (retrying while the server starts), reads the
        advertised channels, builds each protobuf channel's message types from the FileDescriptorSet the
        server advertised (python `protobuf`, nothing of the bench's), subscribes to every channel and
        decodes `/tf` (foxglove.FrameTransforms), `/scene` (foxglove.SceneUpdate) and `/truth`
        (foxglove.PoseInFrame) as they come, until `base_link` has been at least `--until-altitude-m` above
        the ground in `world` and, with `--until-hold`, a `hold` entity has come and been deleted; or until
        `--give-up-s` wall seconds.
    foxglove_client.py stall --url ws://127.0.0.1:P [--stall-s 30]
        A viewer that subscribes to every channel and then never reads (its socket buffers fill): the
        server must drop its messages, not slow the loop.

The last line printed is `RESULT {json}`, which the Rust test parses: the channels advertised (topic,
encoding, schema name and encoding), messages per topic, the frames seen in `/tf` with each child's
parent, the scene's entity ids and deletions, the highest altitude of `base_link` in `world`, how many
`/tf` messages turned each rotor frame, time messages, its own CPU time (`cpu_s`), and `error` when it
gave up.
"""

import argparse
import asyncio
import base64
import json
import math
import struct
import sys
import time
from collections import Counter

import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

SUBPROTOCOL = "foxglove.sdk.v1"
OP_MESSAGE_DATA = 1
OP_TIME = 2


class Decoders:
    """Message classes built from the advertised FileDescriptorSets, by schema name."""

    def __init__(self):
        self.pool = descriptor_pool.DescriptorPool()
        self.classes = {}

    def add(self, name, schema_base64):
        if name in self.classes:
            return
        files = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_base64))
        for file in files.file:
            try:
                self.pool.Add(file)
            except TypeError:
                pass  # already in the pool (a dependency another schema brought)
        self.classes[name] = message_factory.GetMessageClass(self.pool.FindMessageTypeByName(name))

    def decode(self, name, data):
        return self.classes[name].FromString(data)


def quaternion_rotate(q, v):
    """v rotated by the quaternion q = (x, y, z, w)."""
    x, y, z, w = q
    vx, vy, vz = v
    # t = 2 q_vec × v; v' = v + w t + q_vec × t
    tx, ty, tz = 2 * (y * vz - z * vy), 2 * (z * vx - x * vz), 2 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


async def connect(url, give_up_at):
    while True:
        try:
            return await websockets.connect(url, subprotocols=[SUBPROTOCOL], max_size=None)
        except OSError:
            if time.monotonic() > give_up_at:
                raise
            await asyncio.sleep(0.2)


async def advertised(ws, give_up_at):
    """The server's info and its channels (every advertise until the static topics are in)."""
    info, channels = None, {}
    while time.monotonic() < give_up_at:
        data = await asyncio.wait_for(ws.recv(), timeout=max(0.1, give_up_at - time.monotonic()))
        if not isinstance(data, str):
            continue  # a binary message (the server's time broadcast) before every channel is advertised
        message = json.loads(data)
        if message["op"] == "serverInfo":
            info = message
        elif message["op"] == "advertise":
            for channel in message["channels"]:
                channels[channel["id"]] = channel
            if any(c["topic"] == "/scene" for c in channels.values()):
                return info, channels
    raise TimeoutError("no /scene channel advertised")


async def subscribe_all(ws, channels):
    subscriptions = {}
    for i, channel_id in enumerate(sorted(channels), start=1):
        subscriptions[i] = channels[channel_id]
    await ws.send(json.dumps({
        "op": "subscribe",
        "subscriptions": [{"id": i, "channelId": c["id"]} for i, c in subscriptions.items()],
    }))
    return subscriptions


async def watch(args):
    result = {"error": None, "counts": Counter(), "frames": {}, "entities": Counter(), "deletions": Counter(),
              "max_altitude_m": None, "time_messages": 0, "rotor_turns": Counter(), "channels": []}
    last_angle = {}
    give_up_at = time.monotonic() + args.give_up_s
    try:
        ws = await connect(args.url, give_up_at)
        result["subprotocol"] = ws.subprotocol
        info, channels = await advertised(ws, give_up_at)
        result["server_name"] = info.get("name") if info else None
        result["capabilities"] = info.get("capabilities") if info else None
        result["channels"] = [
            {k: c.get(k) for k in ("topic", "encoding", "schemaName", "schemaEncoding")} for c in channels.values()
        ]
        decoders = Decoders()
        for c in channels.values():
            if c.get("schemaEncoding") == "protobuf":
                decoders.add(c["schemaName"], c["schema"])
        subscriptions = await subscribe_all(ws, channels)
        hold_seen = False
        while time.monotonic() < give_up_at:
            try:
                data = await asyncio.wait_for(ws.recv(), timeout=1.0)
            except asyncio.TimeoutError:
                continue
            if isinstance(data, str):
                message = json.loads(data)
                if message["op"] == "advertise":
                    for c in message["channels"]:
                        channels[c["id"]] = c
                    subscriptions.update(await subscribe_new(ws, channels, subscriptions))
                continue
            if data[0] == OP_TIME:
                result["time_messages"] += 1
                continue
            if data[0] != OP_MESSAGE_DATA:
                continue
            subscription, _log_time = struct.unpack_from("<IQ", data, 1)
            payload = data[13:]
            channel = subscriptions.get(subscription)
            if channel is None:
                continue
            topic = channel["topic"]
            result["counts"][topic] += 1
            if channel["encoding"] == "json":
                json.loads(payload)
            elif channel["encoding"] == "protobuf":
                message = decoders.decode(channel["schemaName"], payload)
                if topic == "/tf":
                    tree = {t.child_frame_id: t for t in message.transforms}
                    for child, t in tree.items():
                        result["frames"][child] = t.parent_frame_id
                        if child.startswith("rotor_"):
                            angle = 2 * math.atan2(t.rotation.z, t.rotation.w)
                            if last_angle.get(child, angle) != angle:
                                result["rotor_turns"][child] += 1
                            last_angle[child] = angle
                    if "ned" in tree and "base_link" in tree:
                        ned, body = tree["ned"], tree["base_link"]
                        r = ned.rotation
                        p = body.translation
                        world = quaternion_rotate((r.x, r.y, r.z, r.w), (p.x, p.y, p.z))
                        altitude = world[2] + ned.translation.z
                        best = result["max_altitude_m"]
                        result["max_altitude_m"] = altitude if best is None else max(best, altitude)
                elif topic == "/scene":
                    for entity in message.entities:
                        result["entities"][entity.id] += 1
                        if entity.id == "hold":
                            hold_seen = True
                    for deletion in message.deletions:
                        result["deletions"][deletion.id] += 1
            high = (result["max_altitude_m"] or 0.0) >= args.until_altitude_m
            held = not args.until_hold or (hold_seen and result["deletions"]["hold"] > 0)
            if high and held and result["counts"]["/scene"] > 0:
                break
        else:
            result["error"] = f"gave up after {args.give_up_s} s"
        await ws.close()
    except Exception as e:  # noqa: BLE001  (the test reads the reason)
        result["error"] = f"{type(e).__name__}: {e}"
    return result


async def subscribe_new(ws, channels, subscriptions):
    known = {c["id"] for c in subscriptions.values()}
    fresh = {}
    next_id = max(subscriptions, default=0) + 1
    for channel_id in sorted(channels):
        if channel_id not in known:
            fresh[next_id] = channels[channel_id]
            next_id += 1
    if fresh:
        await ws.send(json.dumps({
            "op": "subscribe",
            "subscriptions": [{"id": i, "channelId": c["id"]} for i, c in fresh.items()],
        }))
    return fresh


async def stall(args):
    result = {"error": None}
    give_up_at = time.monotonic() + 60
    try:
        # A small receive window and no reading: the server's queue for this viewer fills.
        ws = await websockets.connect(args.url, subprotocols=[SUBPROTOCOL], max_size=None, max_queue=1)
        _info, channels = await advertised(ws, give_up_at)
        await subscribe_all(ws, channels)
        result["subscribed"] = len(channels)
        await asyncio.sleep(args.stall_s)
        ws.transport.abort()
    except Exception as e:  # noqa: BLE001
        result["error"] = f"{type(e).__name__}: {e}"
    return result


def main():
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers(dest="command", required=True)
    w = sub.add_parser("watch")
    w.add_argument("--url", required=True)
    w.add_argument("--until-altitude-m", type=float, default=0.8)
    w.add_argument("--until-hold", action="store_true")
    w.add_argument("--give-up-s", type=float, default=120.0)
    s = sub.add_parser("stall")
    s.add_argument("--url", required=True)
    s.add_argument("--stall-s", type=float, default=30.0)
    args = parser.parse_args()
    result = asyncio.run(watch(args) if args.command == "watch" else stall(args))
    result["cpu_s"] = time.process_time()
    print("RESULT " + json.dumps(result), flush=True)
    sys.exit(0)


if __name__ == "__main__":
    main()
