"""The connection sequence QGroundControl runs against a PX4 vehicle, with pymavlink, timed on the wall clock.

Listening on 127.0.0.1:PORT as QGroundControl does (system 255, component 190): the autopilot's heartbeat,
AUTOPILOT_VERSION (REQUEST_MESSAGE 148), the full parameter download (PARAM_REQUEST_LIST, then the missing
indices one by one with PARAM_REQUEST_READ, as QGroundControl retries), the mission, fence and rally lists
(MISSION_REQUEST_LIST, each item, MISSION_ACK), home (REQUEST_MESSAGE 242). Then the commands a ground
station may send that the vehicle does not know or refuses: COMMAND_LONG and COMMAND_INT with ids the
common dialect lacks (to the autopilot and to the simulator), a take-off while disarmed. Prints each step
and one `RESULT {json}` line; `error` names the step that did not complete.

    python qgc_connect.py --port 14550 [--give-up-s 60]
"""

import argparse
import time

from pymavlink import mavutil

from result import run_and_report

AUTOPILOT = 1
SIMULATOR = 51
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_REQUEST_MESSAGE = 512
UNKNOWN_COMMANDS = (31015, 42000)


class Vehicle:
    def __init__(self, port, give_up_s):
        self.m = mavutil.mavlink_connection(
            f"udpin:127.0.0.1:{port}", source_system=255, source_component=190
        )
        self.deadline = time.monotonic() + give_up_s
        self.system = None

    def recv(self, accept, limit_s):
        """The first message `accept` takes within `limit_s` wall seconds (and before the give-up), or None."""
        end = min(time.monotonic() + limit_s, self.deadline)
        while time.monotonic() < end:
            msg = self.m.recv_match(blocking=True, timeout=0.05)
            if msg is not None and msg.get_type() != "BAD_DATA" and accept(msg):
                return msg
        return None

    def from_autopilot(self, kind):
        return lambda msg: msg.get_type() == kind and msg.get_srcComponent() == AUTOPILOT

    def ask(self, send, accept, tries=5, limit_s=0.5):
        """Sends with `send()` until `accept` takes an answer (QGroundControl retries the same way)."""
        for _ in range(tries):
            send()
            answer = self.recv(accept, limit_s)
            if answer is not None:
                return answer
        return None

    def request_message(self, message_id, kind):
        return self.ask(
            lambda: self.m.mav.command_long_send(
                self.system, AUTOPILOT, MAV_CMD_REQUEST_MESSAGE, 0, message_id, 0, 0, 0, 0, 0, 0
            ),
            self.from_autopilot(kind),
        )

    def ack_of(self, command, component):
        return lambda msg: (
            msg.get_type() == "COMMAND_ACK"
            and msg.command == command
            and msg.get_srcComponent() == component
        )


def connect(vehicle, out, steps):
    started = time.monotonic()

    def step(name):
        steps.append([name, round(time.monotonic() - started, 3)])
        print(f"{steps[-1][1]:7.3f} s  {name}", flush=True)

    hb = vehicle.recv(vehicle.from_autopilot("HEARTBEAT"), 30)
    if hb is None:
        raise RuntimeError("no heartbeat from component 1")
    vehicle.system = hb.get_srcSystem()
    out["heartbeat"] = {"type": hb.type, "autopilot": hb.autopilot}
    step("heartbeat")

    version = vehicle.request_message(148, "AUTOPILOT_VERSION")
    if version is None:
        raise RuntimeError("no AUTOPILOT_VERSION")
    out["capabilities"] = version.capabilities
    step("AUTOPILOT_VERSION")

    # Parameters: the list, then whatever is missing by index.
    params = {}
    declared = None
    vehicle.m.mav.param_request_list_send(vehicle.system, AUTOPILOT)
    while True:
        msg = vehicle.recv(vehicle.from_autopilot("PARAM_VALUE"), 0.5)
        if msg is not None:
            declared = msg.param_count
            params[msg.param_index] = (msg.param_id, msg.param_type)
            continue
        if declared is None:
            raise RuntimeError("no PARAM_VALUE")
        missing = [i for i in range(declared) if i not in params]
        if not missing:
            break
        if time.monotonic() > vehicle.deadline:
            raise RuntimeError(f"parameters missing: {missing[:10]}")
        out["params_rerequested"] = out.get("params_rerequested", 0) + len(missing)
        for index in missing:
            vehicle.m.mav.param_request_read_send(vehicle.system, AUTOPILOT, b"", index)
    out["params"] = {
        "declared": declared,
        "received": len(params),
        "names": len({name for name, _ in params.values()}),
        "types": sorted({t for _, t in params.values()}),
    }
    step(f"parameters ({len(params)} of {declared})")

    out["plans"] = {}
    for mission_type, name in ((0, "mission"), (1, "fence"), (2, "rally")):
        count = vehicle.ask(
            lambda: vehicle.m.mav.mission_request_list_send(vehicle.system, AUTOPILOT, mission_type),
            lambda msg: msg.get_type() == "MISSION_COUNT" and msg.mission_type == mission_type,
        )
        if count is None:
            raise RuntimeError(f"no MISSION_COUNT for the {name}")
        items = []
        for seq in range(count.count):
            item = vehicle.ask(
                lambda: vehicle.m.mav.mission_request_int_send(
                    vehicle.system, AUTOPILOT, seq, mission_type
                ),
                lambda msg: msg.get_type() == "MISSION_ITEM_INT" and msg.seq == seq,
            )
            if item is None:
                raise RuntimeError(f"no {name} item {seq}")
            items.append(item.command)
        if count.count:
            vehicle.m.mav.mission_ack_send(vehicle.system, AUTOPILOT, 0, mission_type)
        out["plans"][name] = items
        step(f"{name} list ({count.count} items)")

    home = vehicle.request_message(242, "HOME_POSITION")
    if home is None:
        raise RuntimeError("no HOME_POSITION")
    out["home"] = {"latitude": home.latitude, "longitude": home.longitude, "altitude_mm": home.altitude}
    step("home")
    out["connect_wall_s"] = steps[-1][1]


def commands(vehicle, out):
    """Every command answered: ids the dialect lacks (to both components, long and int), take-off disarmed."""
    answers = {}
    for component in (AUTOPILOT, SIMULATOR):
        for command in UNKNOWN_COMMANDS:
            ack = vehicle.ask(
                lambda: vehicle.m.mav.command_long_send(
                    vehicle.system, component, command, 0, 1, 0, 0, 0, 0, 0, 0
                ),
                vehicle.ack_of(command, component),
            )
            answers[f"long/{component}/{command}"] = None if ack is None else ack.result
    ack = vehicle.ask(
        lambda: vehicle.m.mav.command_int_send(
            vehicle.system, AUTOPILOT, 0, 42000, 0, 0, 1, 0, 0, 0, 0, 0, 0
        ),
        vehicle.ack_of(42000, AUTOPILOT),
    )
    answers[f"int/{AUTOPILOT}/42000"] = None if ack is None else ack.result
    nan = float("nan")
    ack = vehicle.ask(
        lambda: vehicle.m.mav.command_long_send(
            vehicle.system, AUTOPILOT, MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, nan, nan, nan, nan
        ),
        vehicle.ack_of(MAV_CMD_NAV_TAKEOFF, AUTOPILOT),
    )
    answers["takeoff_disarmed"] = None if ack is None else ack.result
    out["acks"] = answers


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--give-up-s", type=float, default=60.0)
    args = parser.parse_args()
    out = {"steps": []}
    vehicle = Vehicle(args.port, args.give_up_s)

    def run():
        connect(vehicle, out, out["steps"])
        commands(vehicle, out)

    run_and_report(run, out)


if __name__ == "__main__":
    main()
