"""MAVSDK's Failure plugin against the vehicle on a UDP port: a GPS failure during a mission and a motor failure
in a hover, as a MAVSDK user tests failsafes.

1. A mission (take-off to 2 m, a waypoint held a minute, land) is flown; at the waypoint the GPS is turned off
   (`Failure.inject(SENSOR_GPS, OFF)`): the fix must be lost and the vehicle's failsafe (STATUSTEXT, landing,
   disarm) follow; the GPS is restored (`OK`) and its fix must come back.
2. Armed again and taken off (`Action.takeoff`); in the hover motor 1 is turned off
   (`Failure.inject(SYSTEM_MOTOR, OFF, 1)`); a while later it is restored. What the vehicle did is for the
   caller to read in the simulator's truth (the `motor_off_wall_s` mark orders it).

Prints progress and one `RESULT {json}` line; `error` names the step that did not complete.

    python mavsdk_failure.py --port 14550 [--give-up-s 180]
"""

import argparse
import asyncio
import math
import time

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
from mavsdk.asyncio.plugins.failure import FailureAsync, FailureType, FailureUnit
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import FixType, TelemetryAsync

from result import run_and_report

EARTH_RADIUS_M = 6_371_000.0


async def until(probe, limit_s, what):
    """Polls `probe()` every 0.1 s until it is true, within `limit_s` wall seconds."""
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        if await probe():
            return
        await asyncio.sleep(0.1)
    raise RuntimeError(f"{what}: not within {limit_s} s")


async def arm(action, limit_s):
    end = time.monotonic() + limit_s
    while True:
        try:
            await action.arm()
            return
        except ActionError:
            if time.monotonic() > end:
                raise
            await asyncio.sleep(1.0)


async def check(port, out):
    started = time.monotonic()
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await mavsdk.first_autopilot(timeout_s=30.0)
        if system is None:
            raise RuntimeError("no autopilot within 30 s")
        telemetry = TelemetryAsync(system)
        action = ActionAsync(system)
        mission = MissionAsync(system)
        texts = []

        async def collect_texts():
            async for text in telemetry.subscribe_status_text():
                texts.append(text.text)

        collector = asyncio.ensure_future(collect_texts())

        async def fix():
            return (await telemetry.gps_info()).fix_type

        await until(lambda: _eq(fix(), FixType.FIX_3D), 30, "a 3D fix")
        home = await telemetry.home()
        # As with PX4: failure injection is off until SYS_FAILURE_EN is 1 (MAVSDK's Failure plugin reads it
        # when it starts).
        await ParamAsync(system).set_param_int("SYS_FAILURE_EN", 1)
        failure = FailureAsync(system)

        def at(north_m, height_m, vehicle_action, loiter_s=None):
            lat = home.latitude_deg + math.degrees(north_m / EARTH_RADIUS_M)
            return MissionItem(
                latitude_deg=lat,
                longitude_deg=home.longitude_deg,
                relative_altitude_m=height_m,
                is_fly_through=False,
                loiter_time_s=loiter_s,
                acceptance_radius_m=0.1,
                vehicle_action=vehicle_action,
            )

        none = MissionItem.VehicleAction.NONE
        await mission.upload_mission(
            MissionPlan(
                [
                    at(0.0, 2.0, MissionItem.VehicleAction.TAKEOFF),
                    at(0.3, 2.0, none, loiter_s=60.0),
                    at(0.0, 0.0, MissionItem.VehicleAction.LAND),
                ]
            )
        )
        await arm(action, 30)
        await mission.start_mission()
        await until(lambda: _ge(mission.mission_progress(), 1), 60, "the mission past its take-off")
        await asyncio.sleep(3.0)
        print(f"{time.monotonic() - started:6.1f} s at the waypoint: GPS off", flush=True)
        await failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0)
        out["gps"] = {"injected": True}
        await until(lambda: _ne(fix(), FixType.FIX_3D), 10, "the fix lost")
        out["gps"]["fix_after_off"] = str(await fix())
        await until(lambda: _not(telemetry.armed()), 60, "landed and disarmed after the GPS loss")
        out["gps"]["failsafe_texts"] = [t for t in texts if "failsafe" in t]
        out["gps"]["landed_disarmed"] = True
        await failure.inject(FailureUnit.SENSOR_GPS, FailureType.OK, 0)
        await until(lambda: _eq(fix(), FixType.FIX_3D), 10, "the fix back after OK")
        out["gps"]["fix_after_ok"] = str(await fix())
        print(f"{time.monotonic() - started:6.1f} s GPS failsafe done: {out['gps']}", flush=True)

        # A hover in position mode (take-off), then motor 1 off.
        await arm(action, 30)
        await action.takeoff()
        await until(lambda: _in_air_high(telemetry), 30, "the take-off")
        await asyncio.sleep(3.0)
        out["motor_off_wall_s"] = round(time.monotonic() - started, 2)
        await failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 1)
        print(f"{out['motor_off_wall_s']:6.1f} s motor 1 off", flush=True)
        await asyncio.sleep(4.0)
        await failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OK, 1)
        out["motor_restored"] = True
        # An unrealised combination is refused, not pretended.
        try:
            await failure.inject(FailureUnit.SENSOR_GYRO, FailureType.OFF, 0)
            out["gyro_off"] = "accepted"
        except Exception as error:  # MAVSDK raises FailureError with the result.
            out["gyro_off"] = str(error)
        collector.cancel()
        out["texts"] = texts[-30:]
    out["wall_s"] = round(time.monotonic() - started, 2)


async def _eq(value, expected):
    return await value == expected


async def _ne(value, expected):
    return await value != expected


async def _not(value):
    return not await value


async def _ge(progress, current):
    return (await progress).current >= current


async def _in_air_high(telemetry):
    return (await telemetry.position()).relative_altitude_m > 1.0


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--give-up-s", type=float, default=180.0)
    args = parser.parse_args()
    out = {}
    run_and_report(lambda: asyncio.run(asyncio.wait_for(check(args.port, out), args.give_up_s)), out)


if __name__ == "__main__":
    main()
