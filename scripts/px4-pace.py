#!/usr/bin/env python3
"""How fast a running PX4 SITL's boot clock runs against this machine's monotonic clock.

    python3 scripts/px4-pace.py [--seconds 15] [--address udpin:0.0.0.0:14540]

Start PX4 first (`start_px4.sh --lidarlite`, nothing else on its companion port). Prints the
boot seconds that passed per monotonic second, from ATTITUDE's `time_boot_ms` (the first and
the last message of the window, and per 5 s). A lockstep SIH (`px4_sitl_default`) on a machine
that cannot wake its threads on time runs slow, and with it every dynamic of the simulated
vehicle: its figures are then a slowed PX4's, not PX4's (a real autopilot keeps real time on
its own processor). Worth a look before a campaign; `campaign-table.py` prints the daemon's own
fit per flight. Needs pymavlink.
"""
import argparse
import time

from pymavlink import mavutil


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--address", default="udpin:0.0.0.0:14540")
    a = ap.parse_args()
    m = mavutil.mavlink_connection(a.address, source_system=199)
    pts = []
    end = time.monotonic() + a.seconds
    last_hb = 0.0
    while time.monotonic() < end:
        now = time.monotonic()
        if now - last_hb > 1.0:  # PX4 streams to a partner it has heard
            m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            last_hb = now
        msg = m.recv_match(type="ATTITUDE", blocking=True, timeout=0.5)
        if msg is not None:
            pts.append((time.monotonic(), msg.time_boot_ms / 1000.0))
    if len(pts) < 2:
        raise SystemExit("no ATTITUDE from PX4 at " + a.address)
    (t0, b0), (t1, b1) = pts[0], pts[-1]
    print(f"{b1 - b0:.2f} s of boot time in {t1 - t0:.2f} s: {(b1 - b0) / (t1 - t0):.4f} of real time")
    k = 0
    for i, (t, b) in enumerate(pts):
        if t - pts[k][0] >= 5.0:
            print(f"  {pts[k][0] - t0:5.1f}–{t - t0:5.1f} s: {(b - pts[k][1]) / (t - pts[k][0]):.4f}")
            k = i


if __name__ == "__main__":
    main()
