#!/usr/bin/env python3
"""A ground station made of pymavlink's `mavutil`, for the bench's interop tests (tests/tests/interop.rs).

    gcs.py flight --port G [--flight-s 20] [--hold-roll-deg 10] [--hold-s 1] [--give-up-s 150]
        Listens on udpin:127.0.0.1:G (the simulator's GCS link), waits for the firmware's and the simulator's
        heartbeats, arms (retrying while TEMPORARILY_REJECTED), takes off (param7 NaN), holds the vehicle rolled
        through the simulator's sim control (HOLD_ATTITUDE, COMMAND_LONG 31010 to component 51), and keeps
        watching until `--flight-s` simulated seconds have passed since the take-off.
    gcs.py hover --port G [--settle-s 3] [--hover-s 20] [--give-up-s 120]
        Arms and takes off like `flight`, lets the hover settle, then measures for `--hover-s` simulated
        seconds how far the truth strays from the firmware's setpoints (position, roll/pitch, yaw).
    gcs.py listen --port L [--sim-s 5] [--wind] [--give-up-s 60]
        Listens on udpin:127.0.0.1:L (e.g. behind MAVProxy) for `--sim-s` simulated seconds from the
        autopilot's first HEARTBEAT; with `--wind`
        sends one sim-control WIND command (zero wind, COMMAND_LONG 31000) and waits for its COMMAND_ACK.

Every message goes through one counter: frames per (type, component), pymavlink's parse errors (bad CRC, bad
prefix, bad length: `total_receive_errors` and BAD_DATA messages), sequence gaps (`mav_loss`, and per
component). Time is the simulated time the simulator stamps on its truth messages; the wall clock only bounds
how long to try.
The last line printed is `RESULT {json}`, which the Rust test parses.
"""

import argparse
import contextlib
import json
import math
import os
import sys
import time
from collections import Counter

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402  (the environment selects MAVLink 2 before the import)

mavlink = mavutil.mavlink

SIM_COMPONENT = 51
AUTOPILOT_COMPONENT = 1
HOLD_ATTITUDE = 31010
WIND = 31000


class GiveUp(Exception):
    """The wall-clock limit ran out before the awaited thing happened."""


@contextlib.contextmanager
def recording_give_up(out):
    """Runs the `with` body; `out["error"]` is then None, or why it gave up (a GiveUp is caught)."""
    try:
        yield
        out["error"] = None
    except GiveUp as e:
        out["error"] = str(e)


class Station:
    """One mavutil connection and everything counted on it."""

    def __init__(self, port, give_up_s):
        self.m = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}",
            dialect="common",
            source_system=255,
            source_component=190,
            robust_parsing=True,
        )
        self.deadline = time.monotonic() + give_up_s
        self.counts = Counter()
        self.last_seq = {}
        self.seq_gaps = Counter()
        self.bad_data = 0
        self.sim_time_s = None
        self.last_stamp_s = None
        self.heartbeats = {}
        self.statustexts = []
        self.acks = []
        self.truth_pos = None
        self.target_pos = None
        self.position_target = None
        self.attitude_target = None
        self.euler_deg = None
        self.watchers = []
        self.last_gcs_heartbeat_s = None

    # ---- receiving ---------------------------------------------------------------------------------

    def pump(self, done, what):
        """Handles messages until `done()` is true; GiveUp (naming `what`) when the wall-clock limit runs out."""
        while not done():
            if time.monotonic() > self.deadline:
                raise GiveUp(f"gave up waiting for {what}")
            msg = self.m.recv_match(blocking=True, timeout=0.2)
            if msg is not None:
                self.handle(msg)

    def handle(self, msg):
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.bad_data += 1
            print(f"bad data: {msg.reason}", flush=True)
            return
        comp = msg.get_srcComponent()
        self.counts[(kind, comp)] += 1
        seq = msg.get_seq()
        last = self.last_seq.get(comp)
        if last is not None:
            self.seq_gaps[comp] += (seq - last - 1) % 256
        self.last_seq[comp] = seq
        if kind == "HEARTBEAT":
            self.heartbeats[comp] = msg
        elif kind == "STATUSTEXT":
            self.statustexts.append((comp, msg.text))
            print(f"statustext from {comp}: {msg.text}", flush=True)
        elif kind == "COMMAND_ACK":
            self.acks.append((comp, msg.command, msg.result))
        elif comp == SIM_COMPONENT and kind == "DEBUG_VECT" and msg.name == "truth_pos":
            self.tick(msg.time_usec)
            self.truth_pos = (msg.x, msg.y, msg.z)
        elif comp == SIM_COMPONENT and kind == "DEBUG_VECT" and msg.name == "target_pos":
            self.target_pos = (msg.x, msg.y, msg.z)
        elif comp == AUTOPILOT_COMPONENT and kind == "POSITION_TARGET_LOCAL_NED":
            self.position_target = msg
        elif comp == AUTOPILOT_COMPONENT and kind == "ATTITUDE_TARGET":
            self.attitude_target = msg
        elif comp == SIM_COMPONENT and kind == "HIL_STATE_QUATERNION":
            self.tick(msg.time_usec)
            self.euler_deg = euler_deg(msg.attitude_quaternion)
        for watch in self.watchers:
            watch(kind, comp, msg)

    def tick(self, time_usec):
        """Advances the simulated clock (seconds since the first truth message) to a truth time stamp.

        A stamp earlier than the last is a fresh simulator clock (the firmware reconnected): time goes on.
        """
        stamp_s = time_usec * 1e-6
        if self.sim_time_s is None:
            self.sim_time_s = 0.0
        elif stamp_s > self.last_stamp_s:
            self.sim_time_s += stamp_s - self.last_stamp_s
        self.last_stamp_s = stamp_s
        # A ground station's own heartbeat, once per simulated second.
        if self.last_gcs_heartbeat_s is None or self.sim_time_s - self.last_gcs_heartbeat_s >= 1.0:
            self.last_gcs_heartbeat_s = self.sim_time_s
            self.m.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def wait_sim(self, seconds, what):
        """Handles messages for `seconds` of simulated time."""
        self.pump(lambda: self.sim_time_s is not None, "the first truth message")
        until = self.sim_time_s + seconds
        self.pump(lambda: self.sim_time_s >= until, what)

    # ---- commanding --------------------------------------------------------------------------------

    def command(self, component, command, params):
        """Sends COMMAND_LONG and returns the result of its COMMAND_ACK from `component`.

        Resends (confirmation + 1) after a simulated second without an answer, as ground stations do.
        """
        for confirmation in range(5):
            seen = len(self.acks)
            self.m.mav.command_long_send(1, component, command, confirmation, *params)
            sent_at = self.sim_time_s

            def answered():
                return any(c == component and cmd == command for c, cmd, _ in self.acks[seen:])

            self.pump(
                lambda: answered() or (sent_at is not None and self.sim_time_s - sent_at >= 1.0),
                f"COMMAND_ACK {command} from component {component}",
            )
            for c, cmd, result in self.acks[seen:]:
                if c == component and cmd == command:
                    print(f"command {command} to {component}: result {result}", flush=True)
                    return result
        raise GiveUp(f"no COMMAND_ACK {command} from component {component} after 5 sends")

    # ---- the report --------------------------------------------------------------------------------

    def result(self):
        mav = self.m.mav
        counts = {f"{kind}/{comp}": n for (kind, comp), n in sorted(self.counts.items())}
        return {
            "frames": mav.total_packets_received,
            "bytes": mav.total_bytes_received,
            "receive_errors": mav.total_receive_errors,
            "bad_data": self.bad_data,
            "seq_lost": self.m.mav_loss,
            "seq_lost_by_component": {str(comp): n for comp, n in sorted(self.seq_gaps.items())},
            "counts": counts,
            "heartbeats": {
                str(comp): {
                    "type": hb.type,
                    "autopilot": hb.autopilot,
                    "base_mode": hb.base_mode,
                    "custom_mode": hb.custom_mode,
                    "mavlink_version": hb.mavlink_version,
                }
                for comp, hb in sorted(self.heartbeats.items())
            },
            "observed_sim_s": self.sim_time_s or 0.0,
            "statustexts": [f"{comp}: {text}" for comp, text in self.statustexts],
        }


def euler_deg(q):
    """Roll, pitch, yaw (degrees) of a (w, x, y, z) FRD → NED quaternion."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return tuple(math.degrees(a) for a in (roll, pitch, yaw))


def nan7():
    return [0.0, 0.0, 0.0, float("nan"), 0.0, 0.0, float("nan")]


def wrap_deg(angle):
    """`angle` wrapped into [-180, 180)."""
    return (angle + 180.0) % 360.0 - 180.0


def arm_and_take_off(s, out):
    """Waits for both heartbeats, arms (retrying while refused for now), takes off and waits for the end of
    the climb; records the results in `out` and returns the simulated time of the take-off's COMMAND_ACK."""
    s.pump(
        lambda: AUTOPILOT_COMPONENT in s.heartbeats and SIM_COMPONENT in s.heartbeats,
        "heartbeats of components 1 and 51",
    )
    print(f"heartbeats from components {sorted(s.heartbeats)}", flush=True)
    arm_tries = 0
    while True:
        arm_tries += 1
        result = s.command(AUTOPILOT_COMPONENT, 400, [1, 0, 0, 0, 0, 0, 0])
        if result != mavlink.MAV_RESULT_TEMPORARILY_REJECTED or arm_tries >= 30:
            break
        s.wait_sim(0.5, "the next arming attempt")
    out["arm_result"] = result
    out["arm_tries"] = arm_tries
    s.pump(
        lambda: s.heartbeats[AUTOPILOT_COMPONENT].base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
        "an armed heartbeat",
    )
    out["armed_heartbeat"] = True
    out["takeoff_result"] = s.command(AUTOPILOT_COMPONENT, 22, nan7())
    takeoff_s = s.sim_time_s
    s.pump(lambda: any("takeoff done" in text for _, text in s.statustexts), "the take-off to finish")
    return takeoff_s


def flight(args):
    s = Station(args.port, args.give_up_s)
    out = {}
    with recording_give_up(out):
        takeoff_s = arm_and_take_off(s, out)
        s.wait_sim(2.0, "the hover to settle")
        out["hover_before_hold"] = {"pos_ned_m": s.truth_pos, "euler_deg": s.euler_deg}

        # The perturbation: the simulator holds the vehicle rolled by hold_roll_deg for hold_s.
        hold = {"max_abs_roll_deg": 0.0, "samples": 0}
        hold_start = None

        def during_hold(kind, comp, msg):
            if kind == "HIL_STATE_QUATERNION" and comp == SIM_COMPONENT:
                if hold_start is not None and s.sim_time_s <= hold_start + args.hold_s:
                    hold["samples"] += 1
                    hold["max_abs_roll_deg"] = max(hold["max_abs_roll_deg"], abs(s.euler_deg[0]))

        s.watchers.append(during_hold)
        out["hold_result"] = s.command(
            SIM_COMPONENT, HOLD_ATTITUDE, [args.hold_roll_deg, 0, 0, args.hold_s, 0, 0, 0]
        )
        hold_start = s.sim_time_s
        s.wait_sim(args.hold_s, "the end of the hold")
        out["hold"] = hold

        # Fly on until flight_s simulated seconds since the take-off, watching the recovery at the end.
        tail = {"max_abs_roll_deg": 0.0, "max_abs_pitch_deg": 0.0, "min_height_m": None, "samples": 0}

        def at_the_end(kind, comp, msg):
            if kind == "HIL_STATE_QUATERNION" and comp == SIM_COMPONENT and s.truth_pos is not None:
                if s.sim_time_s >= takeoff_s + args.flight_s - 2.0:
                    height = -s.truth_pos[2]
                    tail["samples"] += 1
                    tail["max_abs_roll_deg"] = max(tail["max_abs_roll_deg"], abs(s.euler_deg[0]))
                    tail["max_abs_pitch_deg"] = max(tail["max_abs_pitch_deg"], abs(s.euler_deg[1]))
                    low = tail["min_height_m"]
                    tail["min_height_m"] = height if low is None else min(low, height)

        s.watchers.append(at_the_end)
        s.pump(lambda: s.sim_time_s >= takeoff_s + args.flight_s, f"{args.flight_s} s of flight")
        out["last_2s"] = tail
        out["flight_sim_s"] = s.sim_time_s - takeoff_s
    out.update(s.result())
    report(out)


def hover(args):
    """Arms, takes off, lets the hover settle, then compares the truth with the firmware's setpoints for
    `hover_s` simulated seconds: position against POSITION_TARGET_LOCAL_NED (its horizontal part is in the
    estimator's frame, relative to the mark, so the mark's truth position is added), roll and pitch against
    ATTITUDE_TARGET, yaw against POSITION_TARGET_LOCAL_NED's yaw."""
    s = Station(args.port, args.give_up_s)
    out = {}
    errors = {
        "position_samples": 0,
        "attitude_samples": 0,
        "max_altitude_error_m": 0.0,
        "max_horizontal_error_m": 0.0,
        "max_roll_error_deg": 0.0,
        "max_pitch_error_deg": 0.0,
        "max_yaw_error_deg": 0.0,
        "setpoints_without_horizontal": 0,
    }
    measuring = False

    def measure(kind, comp, msg):
        if not measuring or comp != SIM_COMPONENT or s.position_target is None:
            return
        sp = s.position_target
        if kind == "DEBUG_VECT" and msg.name == "truth_pos" and s.target_pos is not None:
            errors["position_samples"] += 1
            errors["max_altitude_error_m"] = max(errors["max_altitude_error_m"], abs(msg.z - sp.z))
            if sp.type_mask & 0b11:
                errors["setpoints_without_horizontal"] += 1
            else:
                north = s.target_pos[0] + sp.x
                east = s.target_pos[1] + sp.y
                horizontal = math.hypot(msg.x - north, msg.y - east)
                errors["max_horizontal_error_m"] = max(errors["max_horizontal_error_m"], horizontal)
        elif kind == "HIL_STATE_QUATERNION" and s.attitude_target is not None:
            errors["attitude_samples"] += 1
            roll, pitch, yaw = s.euler_deg
            roll_sp, pitch_sp, _ = euler_deg(s.attitude_target.q)
            for key, error in (
                ("max_roll_error_deg", wrap_deg(roll - roll_sp)),
                ("max_pitch_error_deg", wrap_deg(pitch - pitch_sp)),
                ("max_yaw_error_deg", wrap_deg(yaw - math.degrees(sp.yaw))),
            ):
                errors[key] = max(errors[key], abs(error))

    s.watchers.append(measure)
    with recording_give_up(out):
        arm_and_take_off(s, out)
        s.wait_sim(args.settle_s, "the hover to settle")
        measuring = True
        start_s = s.sim_time_s
        s.wait_sim(args.hover_s, f"{args.hover_s} s of hover")
        measuring = False
        out["hover_sim_s"] = s.sim_time_s - start_s
        out["setpoint"] = {
            "pos_ned_m": [s.position_target.x, s.position_target.y, s.position_target.z],
            "yaw_deg": math.degrees(s.position_target.yaw),
            "mark_ned_m": s.target_pos,
        }
    out["hover"] = errors
    out.update(s.result())
    report(out)


def listen(args):
    s = Station(args.port, args.give_up_s)
    out = {}
    with recording_give_up(out):
        # The simulator freewheels until a firmware answers: count simulated time from the autopilot's
        # first HEARTBEAT, so the firmware's traffic is part of what is listened to.
        s.pump(
            lambda: s.sim_time_s is not None and AUTOPILOT_COMPONENT in s.heartbeats,
            "the first truth message and the autopilot's HEARTBEAT",
        )
        start_s = s.sim_time_s
        if args.wind:
            out["wind_result"] = s.command(SIM_COMPONENT, WIND, [0, 0, 0, 0, 0, 0, 0])
        s.pump(
            lambda: s.sim_time_s - start_s >= args.sim_s,
            f"{args.sim_s} s of simulated time",
        )
    out.update(s.result())
    report(out)


def report(out):
    print(
        f"pymavlink: {out['frames']} frames checked, {out['receive_errors']} receive errors, "
        f"{out['bad_data']} BAD_DATA, {out['seq_lost']} lost by sequence, "
        f"{out['observed_sim_s']:.1f} s simulated",
        flush=True,
    )
    print("RESULT " + json.dumps(out, default=str), flush=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="mode", required=True)
    f = sub.add_parser("flight")
    f.add_argument("--port", type=int, required=True)
    f.add_argument("--flight-s", type=float, default=20.0)
    f.add_argument("--hold-roll-deg", type=float, default=10.0)
    f.add_argument("--hold-s", type=float, default=1.0)
    f.add_argument("--give-up-s", type=float, default=150.0)
    h = sub.add_parser("hover")
    h.add_argument("--port", type=int, required=True)
    h.add_argument("--settle-s", type=float, default=3.0)
    h.add_argument("--hover-s", type=float, default=20.0)
    h.add_argument("--give-up-s", type=float, default=120.0)
    li = sub.add_parser("listen")
    li.add_argument("--port", type=int, required=True)
    li.add_argument("--sim-s", type=float, default=5.0)
    li.add_argument("--wind", action="store_true")
    li.add_argument("--give-up-s", type=float, default=60.0)
    args = parser.parse_args()
    {"flight": flight, "hover": hover, "listen": listen}[args.mode](args)


if __name__ == "__main__":
    sys.exit(main())
