#!/usr/bin/env python3
"""A plain pymavlink ground station for PX4 SITL, for the real-PX4 tests (tests/tests/px4.rs).

    px4_takeoff.py --port P [--hover-s 60] [--give-up-s 300]
        Listens on udpin:127.0.0.1:P (PX4's API link, 14540 + its instance), waits for PX4's HEARTBEAT, arms
        with MAV_CMD_COMPONENT_ARM_DISARM (retrying while PX4 answers TEMPORARILY_REJECTED: its estimator
        settling), takes off with MAV_CMD_NAV_TAKEOFF with param7 NaN (PX4's default take-off height), and
        watches for `--hover-s` seconds of PX4's own time (in lockstep: the simulated time) after the take-off.

PX4's time is its `time_boot_ms` (ATTITUDE, LOCAL_POSITION_NED), which in lockstep follows the simulator's
clock; the wall clock only bounds how long to try. The last line printed is `RESULT {json}`: the ACK results,
the modes seen, the arming state, PX4's own estimate of its height above home (GLOBAL_POSITION_INT
relative_alt) over the last half of the hover and of its local position at the end (LOCAL_POSITION_NED, m),
every STATUSTEXT of severity WARNING or worse, the commands whose ACK was lost but whose effect was seen, and
the messages PX4 was asked to stop streaming.
"""

import argparse
import json
import math
import os
import time

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402  (the environment selects MAVLink 2 before the import)

mavlink = mavutil.mavlink
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
# What `Px4.pump` reads (ATTITUDE for its time_boot_ms); PX4 is asked to stream nothing else.
READ_KINDS = {"HEARTBEAT", "COMMAND_ACK", "STATUSTEXT", "ATTITUDE", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED"}


class GiveUp(Exception):
    """The wall-clock limit ran out before the awaited thing happened."""


def px4_mode(custom_mode):
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    names = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED"}
    subs = {2: "TAKEOFF", 3: "LOITER", 4: "MISSION", 5: "RTL", 6: "LAND"}
    name = names.get(main, f"main {main}")
    return f"{name}.{subs.get(sub, sub)}" if main == 4 else name


class Px4:
    """One connection to PX4's API link."""

    def __init__(self, port, give_up_s):
        self.m = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=245, source_component=190, robust_parsing=True
        )
        self.deadline = time.monotonic() + give_up_s
        self.boot_ms = None
        self.armed = False
        self.modes = []
        self.warnings = []
        self.altitudes = []
        self.local_ned_m = None
        self.acks_lost = []
        self.heard = set()
        self.ack = None

    def pump(self):
        """Reads what has come (a fifth of a second at most)."""
        if time.monotonic() > self.deadline:
            raise GiveUp(f"gave up at PX4 time {self.boot_ms} ms")
        msg = self.m.recv_match(blocking=True, timeout=0.2)
        if msg is None or msg.get_srcComponent() != 1:
            return
        kind = msg.get_type()
        self.heard.add((kind, msg.get_msgId()))
        if hasattr(msg, "time_boot_ms"):
            self.boot_ms = msg.time_boot_ms
        if kind == "HEARTBEAT":
            self.armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            mode = px4_mode(msg.custom_mode)
            if not self.modes or self.modes[-1] != mode:
                self.modes.append(mode)
        elif kind == "COMMAND_ACK":
            self.ack = msg
        elif kind == "GLOBAL_POSITION_INT":
            self.altitudes.append((msg.time_boot_ms, msg.relative_alt / 1000.0))
        elif kind == "LOCAL_POSITION_NED":
            self.local_ned_m = [round(msg.x, 3), round(msg.y, 3), round(msg.z, 3)]
        elif kind == "STATUSTEXT" and msg.severity <= mavlink.MAV_SEVERITY_WARNING:
            self.warnings.append(msg.text)

    def stream_only(self, kept, listen_s=1.0):
        """Asks PX4 to stop streaming every message this script does not read (SET_MESSAGE_INTERVAL −1 for
        each kind `pump` heard within `listen_s` of wall time but `kept`), as a ground station that streams
        only what it shows does. At a speed factor of 20 PX4's API link sends more than pymavlink parses on a shared
        core, and the socket then drops what overflows: ACKs and HEARTBEATs among it, so that an arming was
        missed until PX4's preflight auto-disarm (10 s of its time, half a second of wall time) undid it."""
        until = time.monotonic() + listen_s
        while time.monotonic() < until:
            self.pump()
        silenced = sorted(kind for kind in self.heard if kind[0] not in kept)
        for _, msg_id in silenced:
            self.m.mav.command_long_send(
                self.m.target_system, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, -1, 0, 0, 0, 0, 0
            )
        return [name for name, _ in silenced]

    def wait(self, done):
        while not done():
            self.pump()

    def command(self, command, params, applied):
        """COMMAND_LONG to PX4; its COMMAND_ACK result, resent after three seconds without one.

        At a large speed factor PX4 streams faster than this script may read, and the socket drops what
        overflows, an ACK among it. Before resending, `applied()` is asked whether PX4's telemetry already
        shows the command done (armed, or the take-off mode): then it is taken as accepted, and the lost ACK
        is noted, rather than sent twice (a second take-off from the hold is a second climb)."""
        for attempt in range(5):
            self.ack = None
            self.m.mav.command_long_send(self.m.target_system, 1, command, attempt, *params)
            sent = time.monotonic()
            while time.monotonic() - sent < 3.0:
                self.pump()
                if self.ack is not None and self.ack.command == command:
                    return self.ack.result
            if applied():
                self.acks_lost.append(command)
                return ACCEPTED
        raise GiveUp(f"no COMMAND_ACK for {command}")

    def sleep_px4(self, seconds):
        start = self.boot_ms
        self.wait(lambda: self.boot_ms is not None and self.boot_ms - start >= seconds * 1000)


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--hover-s", type=float, default=60.0)
    parser.add_argument("--give-up-s", type=float, default=300.0)
    args = parser.parse_args()
    px4 = Px4(args.port, args.give_up_s)
    result = {}
    try:
        px4.m.wait_heartbeat(timeout=args.give_up_s)
        result["silenced"] = px4.stream_only(READ_KINDS)
        px4.wait(lambda: px4.boot_ms is not None)
        arm_results = []
        while True:
            arm = px4.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1, 0, 0, 0, 0, 0, 0], lambda: px4.armed)
            arm_results.append(arm)
            if arm != TEMPORARILY_REJECTED:
                break
            px4.sleep_px4(1.0)
        result["arm_results"] = arm_results
        nan = float("nan")
        result["takeoff_result"] = px4.command(
            mavlink.MAV_CMD_NAV_TAKEOFF, [0, 0, 0, nan, nan, nan, nan], lambda: "AUTO.TAKEOFF" in px4.modes
        )
        takeoff_ms = px4.boot_ms
        result["takeoff_at_s"] = takeoff_ms / 1000.0
        px4.sleep_px4(args.hover_s)
        half = takeoff_ms + args.hover_s * 500
        late = [a for t, a in px4.altitudes if t >= half]
        result["height_min_m"] = min(late) if late else None
        result["height_max_m"] = max(late) if late else None
        result["hover_end_s"] = px4.boot_ms / 1000.0
        result["local_ned_m"] = px4.local_ned_m
    except GiveUp as e:
        result["gave_up"] = str(e)
    result["armed"] = px4.armed
    result["modes"] = px4.modes
    result["warnings"] = px4.warnings
    result["acks_lost"] = px4.acks_lost
    print("RESULT " + json.dumps(result, allow_nan=False, default=lambda x: None if math.isnan(x) else x))


if __name__ == "__main__":
    main()
