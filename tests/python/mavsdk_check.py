"""MAVSDK (the native Python binding, `mavsdk` 4) against the vehicle on a UDP port, as a MAVSDK user would.

Connects (listening on 127.0.0.1:PORT, as MAVSDK does), then in turn: telemetry (home, GPS fix, battery
voltage and remaining), parameters (all listed, one float set and read back, one int read), the mission
(download, upload of take-off / two waypoints / land around home, started, armed, flown until MAVSDK says it
is finished and the vehicle disarmed). Prints progress lines and one `RESULT {json}` line; every check it
could not make is in `error` (the Rust test asserts on the values).

    python mavsdk_check.py --port 14550 [--give-up-s 180] [--connect-s 30]
"""

import argparse
import asyncio
import math
import time

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import FixType, TelemetryAsync

from result import run_and_report

EARTH_RADIUS_M = 6_371_000.0


def offset(home, north_m, east_m):
    """Latitude and longitude `north_m`, `east_m` from `home` (degrees)."""
    lat = home.latitude_deg + math.degrees(north_m / EARTH_RADIUS_M)
    lon = home.longitude_deg + math.degrees(
        east_m / (EARTH_RADIUS_M * math.cos(math.radians(home.latitude_deg)))
    )
    return lat, lon


def item(home, north_m, east_m, height_m, action):
    lat, lon = offset(home, north_m, east_m)
    return MissionItem(
        latitude_deg=lat,
        longitude_deg=lon,
        relative_altitude_m=height_m,
        is_fly_through=False,
        # MAVSDK's default (1 m) would count the half-metre legs reached before they start.
        acceptance_radius_m=0.1,
        vehicle_action=action,
    )


async def first(generator, accept, limit_s, what):
    """The first value of `generator` that `accept` takes, within `limit_s` wall seconds."""

    async def scan():
        async for value in generator:
            if accept(value):
                return value

    try:
        return await asyncio.wait_for(scan(), limit_s)
    except asyncio.TimeoutError:
        raise RuntimeError(f"no {what} within {limit_s} s") from None


async def check(port, give_up_s, connect_s, out):
    started = time.monotonic()
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await mavsdk.first_autopilot(timeout_s=connect_s)
        if system is None:
            raise RuntimeError(f"no autopilot within {connect_s} s")
        out["connected_s"] = round(time.monotonic() - started, 2)
        out["autopilot"] = str(await system.autopilot_type())
        telemetry = TelemetryAsync(system)
        param = ParamAsync(system)
        mission = MissionAsync(system)
        action = ActionAsync(system)
        print(f"connected after {out['connected_s']} s, autopilot {out['autopilot']}", flush=True)

        # Telemetry: a 3D GPS fix, the battery, home.
        gps = await first(
            telemetry.subscribe_gps_info(), lambda g: g.fix_type == FixType.FIX_3D, 30, "3D GPS fix"
        )
        out["gps"] = {"fix_type": str(gps.fix_type), "satellites": gps.num_satellites}
        battery = await first(
            telemetry.subscribe_battery(), lambda b: b.voltage_v > 0, 30, "battery voltage"
        )
        out["battery"] = {
            "voltage_v": battery.voltage_v,
            "remaining_percent": battery.remaining_percent,
        }
        home = await first(
            telemetry.subscribe_home(), lambda h: h.latitude_deg != 0.0, 30, "home position"
        )
        out["home"] = {
            "latitude_deg": home.latitude_deg,
            "longitude_deg": home.longitude_deg,
            "absolute_altitude_m": home.absolute_altitude_m,
        }
        print(f"gps {out['gps']}, battery {out['battery']}, home {out['home']}", flush=True)

        # Parameters: all of them, one float set and read back, one int.
        every = await param.get_all_params()
        out["params"] = {
            "int": len(every.int_params),
            "float": len(every.float_params),
            "names": sorted([p.name for p in every.int_params] + [p.name for p in every.float_params]),
        }
        before = await param.get_param_float("MPC_XY_CRUISE")
        await param.set_param_float("MPC_XY_CRUISE", 0.4)
        after = await param.get_param_float("MPC_XY_CRUISE")
        out["params"].update(
            cruise_before=before,
            cruise_after=after,
            failure_enabled=await param.get_param_int("SYS_FAILURE_EN"),
        )
        print(f"params {len(out['params']['names'])}, MPC_XY_CRUISE {before} -> {after}", flush=True)

        # The mission: download (empty), upload, download again; armed, then started (MAVSDK's order), flown.
        out["mission"] = {"downloaded_before": len((await mission.download_mission()).mission_items)}
        action_none = MissionItem.VehicleAction.NONE
        plan = MissionPlan(
            [
                item(home, 0.0, 0.0, 2.0, MissionItem.VehicleAction.TAKEOFF),
                item(home, 0.5, 0.0, 2.0, action_none),
                item(home, 0.5, 0.5, 2.5, action_none),
                item(home, 0.0, 0.0, 0.0, MissionItem.VehicleAction.LAND),
            ]
        )
        await mission.upload_mission(plan)
        back = await mission.download_mission()
        out["mission"]["uploaded"] = len(plan.mission_items)
        out["mission"]["downloaded_after"] = len(back.mission_items)
        arm_tries = 0
        while True:
            arm_tries += 1
            try:
                await action.arm()
                break
            except ActionError as error:
                if time.monotonic() - started > give_up_s:
                    raise RuntimeError(f"arming refused to the end: {error}") from None
                await asyncio.sleep(1.0)
        out["mission"]["arm_tries"] = arm_tries
        await mission.start_mission()
        print(f"mission uploaded, armed after {arm_tries} tries, started", flush=True)
        progress = []
        in_air_seen = False
        while True:
            p = await mission.mission_progress()
            if not progress or progress[-1] != [p.current, p.total]:
                progress.append([p.current, p.total])
            in_air_seen = in_air_seen or await telemetry.in_air()
            if await mission.is_mission_finished() and not await telemetry.armed():
                break
            if time.monotonic() - started > give_up_s:
                raise RuntimeError(f"mission not finished: progress {progress}")
            await asyncio.sleep(0.2)
        out["mission"].update(
            progress=progress,
            finished=True,
            in_air_seen=in_air_seen,
            flight_mode=str(await telemetry.flight_mode()),
        )
        print(f"mission finished: progress {progress}", flush=True)
    out["wall_s"] = round(time.monotonic() - started, 2)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--port", type=int, required=True)
    parser.add_argument("--give-up-s", type=float, default=180.0)
    parser.add_argument("--connect-s", type=float, default=30.0, help="wait this long for the autopilot")
    args = parser.parse_args()
    out = {}
    limit_s = args.give_up_s + args.connect_s
    check_all = check(args.port, args.give_up_s, args.connect_s, out)
    run_and_report(lambda: asyncio.run(asyncio.wait_for(check_all, limit_s)), out)


if __name__ == "__main__":
    main()
