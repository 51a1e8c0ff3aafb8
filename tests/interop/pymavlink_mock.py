"""pymavlink (independent MAVLink implementation, dialect compiled by its own mavgen) against the
mock autopilot: decodes HEARTBEAT, BOATLAND_SIM_TRUTH and BOATLAND_TOUCHDOWN, sends COMMAND_LONGs
and checks that each gets exactly one COMMAND_ACK.

Usage: python pymavlink_mock.py PORT   (the mock runs the interop bench: hover 1.5 m over a static deck)
"""
import json
import math
import os
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

port = int(sys.argv[1])
m = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", dialect="boatland", source_system=255, source_component=190)
mav = mavutil.mavlink
acks = []


def beat():
    m.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE)


def wait(pred, what, timeout=10.0):
    end = time.time() + timeout
    last_beat = 0.0
    while time.time() < end:
        if time.time() - last_beat > 0.5:
            beat()
            last_beat = time.time()
        msg = m.recv_match(blocking=True, timeout=0.2)
        if msg is None:
            continue
        if msg.get_type() == "COMMAND_ACK":
            acks.append((msg.command, msg.result, time.time()))
        if pred(msg):
            return msg
    sys.exit(f"timed out waiting for {what}")


hb = wait(lambda x: x.get_type() == "HEARTBEAT" and x.get_srcComponent() == 1, "HEARTBEAT")
assert hb.autopilot == mav.MAV_AUTOPILOT_PX4 and hb.type == mav.MAV_TYPE_QUADROTOR, hb
assert hb.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, hb
main, sub = (hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF
assert (main, sub) == (4, 3), f"expected Hold (AUTO.LOITER), got main {main} sub {sub}"
assert m.mavlink20(), "MAVLink 2"

truth = wait(lambda x: x.get_type() == "BOATLAND_SIM_TRUTH", "BOATLAND_SIM_TRUTH")
assert all(math.isfinite(getattr(truth, f)) for f in ("x", "y", "z", "boat_x", "boat_z", "boat_yaw")), truth
height = truth.boat_z - truth.z
assert 1.0 < height < 2.0, f"drone {height:.2f} m above the deck"

sent = []


def command(cmd, *params, expect=0):
    p = list(params) + [0.0] * (7 - len(params))
    m.mav.command_long_send(1, 1, cmd, 0, *p)
    sent.append(cmd)
    ack = wait(lambda x: x.get_type() == "COMMAND_ACK" and x.command == cmd, f"ack of {cmd}")
    assert ack.result == expect, f"command {cmd}: result {ack.result}, expected {expect}"
    return ack


# Booted in the air (the bench scenario): armed already; arming again is accepted.
command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 100000, expect=mav.MAV_RESULT_FAILED)
command(mav.MAV_CMD_DO_SET_SERVO, 1, 1500, expect=mav.MAV_RESULT_UNSUPPORTED)
command(mav.MAV_CMD_REQUEST_MESSAGE, 42102, expect=mav.MAV_RESULT_FAILED)  # no touchdown yet
command(mav.MAV_CMD_NAV_LAND)
td = wait(lambda x: x.get_type() == "BOATLAND_TOUCHDOWN", "BOATLAND_TOUCHDOWN", timeout=15)
assert td.on_deck == 1 and td.success == 1, td
assert td.landing_error < 0.3 and 0.3 < td.vertical_speed < 1.0, td
# REQUEST_MESSAGE: the message first, then the ack.
m.mav.command_long_send(1, 1, mav.MAV_CMD_REQUEST_MESSAGE, 0, 42102, 0, 0, 0, 0, 0, 0)
sent.append(mav.MAV_CMD_REQUEST_MESSAGE)
again = wait(lambda x: x.get_type() in ("BOATLAND_TOUCHDOWN", "COMMAND_ACK") and not (x.get_type() == "COMMAND_ACK" and x.command != mav.MAV_CMD_REQUEST_MESSAGE), "requested touchdown")
assert again.get_type() == "BOATLAND_TOUCHDOWN", f"the message must come before its ack, got {again}"
wait(lambda x: x.get_type() == "COMMAND_ACK" and x.command == mav.MAV_CMD_REQUEST_MESSAGE, "ack of REQUEST_MESSAGE")
# Let any duplicate ack arrive, then count.
end = time.time() + 0.5
while time.time() < end:
    x = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.1)
    if x is not None:
        acks.append((x.command, x.result, time.time()))
assert len(acks) == len(sent), f"{len(sent)} commands, {len(acks)} acks: {acks}"
print(json.dumps({"ok": True, "commands": len(sent), "acks": len(acks), "touchdown": td.to_dict()}))
