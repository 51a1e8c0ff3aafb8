"""MAVSDK (the real libmavsdk, through mavsdk_server) against the mock autopilot: sees a PX4
system in Hold, arms, takes off, flies an offboard velocity segment north, lands, disarms.

Usage: python mavsdk_flight.py MOCK_PORT GRPC_PORT
"""
import asyncio
import sys
import warnings

# 3.17.4 is the last gRPC release under the name "mavsdk" (pinned on purpose: its wheel ships
# mavsdk_server); it warns that the name moves to the native binding in 4.x.
warnings.filterwarnings("ignore", category=FutureWarning)
from mavsdk import System  # noqa: E402
from mavsdk.offboard import VelocityNedYaw  # noqa: E402


async def first(stream, pred, what, timeout):
    async def go():
        async for x in stream:
            if pred(x):
                return x
    try:
        return await asyncio.wait_for(go(), timeout)
    except asyncio.TimeoutError:
        sys.exit(f"timed out waiting for {what}")


async def main():
    port, grpc = int(sys.argv[1]), int(sys.argv[2])
    drone = System(port=grpc)
    await drone.connect(system_address=f"udpout://127.0.0.1:{port}")
    await first(drone.core.connection_state(), lambda s: s.is_connected, "connection", 20)
    mode = await first(drone.telemetry.flight_mode(), lambda m: True, "flight mode", 10)
    assert str(mode) == "HOLD", f"PX4 custom mode decoded as {mode}"
    version = await drone.info.get_version()
    assert (version.flight_sw_major, version.flight_sw_minor) == (1, 15), version
    print("MAVSDK: connected to a PX4 system in", mode, "flight sw", version.flight_sw_major, version.flight_sw_minor, flush=True)
    await drone.action.arm()
    await first(drone.telemetry.armed(), lambda a: a, "armed", 5)
    await drone.action.takeoff()
    await first(drone.telemetry.in_air(), lambda a: a, "in air", 10)
    await first(drone.telemetry.flight_mode(), lambda m: str(m) == "HOLD", "Hold after the take-off", 15)
    print("MAVSDK: took off", flush=True)
    await drone.offboard.set_velocity_ned(VelocityNedYaw(1.0, 0.0, 0.0, 0.0))
    await asyncio.sleep(1.5)
    await drone.offboard.start()
    await first(drone.telemetry.flight_mode(), lambda m: str(m) == "OFFBOARD", "OFFBOARD", 5)
    p0 = await first(drone.telemetry.position_velocity_ned(), lambda p: True, "position", 5)
    await asyncio.sleep(3.0)
    p1 = await first(drone.telemetry.position_velocity_ned(), lambda p: True, "position", 5)
    moved = p1.position.north_m - p0.position.north_m
    # PX4 holds its *estimated* velocity at the setpoint (0.8 of a step after 3 s, the measured
    # response); the position follows the truth, which is off by the estimate's bias (σ 0.27
    # m/s per axis on the mock, as on PX4 SIH), so the distance flown only says it moved.
    vn = p1.velocity.north_m_s
    assert 0.6 < vn < 1.2, f"estimated north velocity {vn:.2f} m/s after 3 s at 1 m/s (PX4-like velocity response)"
    assert moved > 0.3, f"moved {moved:.2f} m north in 3 s at 1 m/s"
    await drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
    await asyncio.sleep(1.0)
    await drone.offboard.stop()
    print(f"MAVSDK: offboard segment flown ({moved:.2f} m north, estimate {vn:.2f} m/s)", flush=True)
    await drone.action.land()
    await first(drone.telemetry.in_air(), lambda a: not a, "landed", 30)
    await drone.action.disarm()
    await first(drone.telemetry.armed(), lambda a: not a, "disarmed", 5)
    print("MAVSDK: landed and disarmed", flush=True)


asyncio.run(asyncio.wait_for(main(), 120))
