"""MAVSDK-Python 4.1 flies plant-sitl as it flies PX4 (real time, --speed 1; each test bounded)."""
from __future__ import annotations

import asyncio
import math

import pytest

from .conftest import arm_when_ready, until

pytest.importorskip("mavsdk")
HOME = (47.397742, 8.545594, 488.0)          # configs/sitl.yaml (PX4 SITL's default home)


def _offset(north_m, east_m):
    from plant_sitl.geo import GeoOrigin, LocalGeo
    return LocalGeo(GeoOrigin(*HOME)).reproject(north_m, east_m)


async def _health_telemetry_parameters(system):
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    tel, prm = TelemetryAsync(system), ParamAsync(system)

    async def healthy():
        h = await tel.health()
        return h.is_local_position_ok and h.is_global_position_ok and h.is_home_position_ok \
            and h.is_armable
    await until(healthy, 15.0, "health: local/global/home position ok and armable")
    pos = await tel.position()
    assert abs(pos.latitude_deg - HOME[0]) < 1e-5 and abs(pos.longitude_deg - HOME[1]) < 1e-5
    assert abs(pos.relative_altitude_m) < 0.2
    home = await tel.home()
    assert abs(home.absolute_altitude_m - HOME[2]) < 0.1
    assert not await tel.armed()
    # parameters the SITL serves: read, set, read back
    assert await prm.get_param_float("COM_OF_LOSS_T") == pytest.approx(1.0)
    assert await prm.get_param_float("MPC_THR_HOVER") == pytest.approx(0.5)
    await prm.set_param_float("COM_OF_LOSS_T", 1.5)
    assert await prm.get_param_float("COM_OF_LOSS_T") == pytest.approx(1.5)
    assert await prm.get_param_int("MAV_SYS_ID") == 1


def test_connect_health_telemetry_and_parameters(mavsdk_run):
    mavsdk_run(_health_telemetry_parameters, timeout_s=40.0)


async def _mission_then_rtl(system):
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    tel, act, mis = TelemetryAsync(system), ActionAsync(system), MissionAsync(system)

    def wp(n, e, up):
        lat, lon = _offset(n, e)
        return MissionItem(lat, lon, up, 5.0, True, float("nan"), float("nan"),
                           MissionItem.CameraAction.NONE, float("nan"), float("nan"), 1.0,
                           float("nan"), float("nan"), MissionItem.VehicleAction.NONE)
    plan = MissionPlan([wp(8, 0, 4), wp(8, 8, 4), wp(0, 8, 4)])
    await mis.set_return_to_launch_after_mission(False)
    await mis.upload_mission(plan)
    down = await mis.download_mission()
    assert len(down.mission_items) == 3
    assert abs(down.mission_items[1].latitude_deg - plan.mission_items[1].latitude_deg) < 1e-6
    await arm_when_ready(act)
    await mis.start_mission()

    async def finished():
        return await mis.is_mission_finished()
    await until(finished, 45.0, "the mission to finish")
    async def at_last_waypoint():             # (telemetry may trail on a loaded host)
        p = (await tel.position_velocity_ned()).position
        return math.hypot(p.north_m - 0.0, p.east_m - 8.0) < 1.5 and abs(-p.down_m - 4.0) < 1.0
    await until(at_last_waypoint, 5.0, "holding at the last waypoint (0, 8, -4)")
    await act.return_to_launch()

    async def landed_disarmed():
        return not await tel.armed()
    await until(landed_disarmed, 45.0, "RTL: landed and auto-disarmed")
    p = await tel.position_velocity_ned()
    assert math.hypot(p.position.north_m, p.position.east_m) < 1.0


def test_mission_of_three_waypoints_then_rtl(mavsdk_run):
    mavsdk_run(_mission_then_rtl, timeout_s=110.0)


async def _offboard_local_global_goto(system):
    from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, PositionGlobalYaw, PositionNedYaw
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync
    tel, act, off = TelemetryAsync(system), ActionAsync(system), OffboardAsync(system)
    await arm_when_ready(act)
    await off.set_position_ned(PositionNedYaw(0.0, 0.0, -3.0, 0.0))
    await off.start()

    last = {}

    async def follow():                 # telemetry by subscription, as MAVSDK users do
        async for pv in tel.subscribe_position_velocity_ned():
            last["ned"] = (pv.position.north_m, pv.position.east_m, pv.position.down_m)
    task = asyncio.create_task(follow())

    async def at(n, e, d, tol=0.5):
        async def near():
            return "ned" in last and math.dist(last["ned"], (n, e, d)) < tol
        return near
    await until(await at(0.0, 0.0, -3.0), 15.0, "offboard local position (0, 0, -3)")
    lat, lon = _offset(6.0, -4.0)
    target = PositionGlobalYaw(lat, lon, 4.0, 0.0, PositionGlobalYaw.AltitudeType.REL_HOME)
    await off.set_position_global(target)
    await until(await at(6.0, -4.0, -4.0), 15.0, "offboard global position (6, -4, -4)")
    await asyncio.sleep(2.0)                      # longer than COM_OF_LOSS_T + delay
    assert await tel.flight_mode() == FlightMode.OFFBOARD and await off.is_active()
    await off.stop()
    # goto_location: MAVSDK 4.1 sends DO_REPOSITION in MAV_FRAME_GLOBAL, which PX4 main
    # refuses (MAV_RESULT_UNSUPPORTED_MAV_FRAME); so does the SITL
    refused = None
    try:
        await act.goto_location(lat, lon, HOME[2] + 6.0, 0.0)
    except ActionError as exc:
        refused = str(exc)
    assert refused is not None and "goto_location" in refused
    await act.land()

    async def disarmed():
        return not await tel.armed()
    await until(disarmed, 30.0, "landed and auto-disarmed")
    task.cancel()


def test_offboard_local_then_global_and_goto_refused_as_px4(mavsdk_run):
    mavsdk_run(_offboard_local_global_goto, timeout_s=90.0)
