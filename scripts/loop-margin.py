#!/usr/bin/env python3
"""Phase and gain margin of the daemon's horizontal loop on a fitted autopilot velocity response.

The plant is the autopilot's velocity loop as the companion sees it: v = K e^{-sL} / (tau s + 1)
v_cmd (PX4 SIH, measured: K 0.8, tau 0.6 s, L 0.1-0.2 s; see AUTOPILOTS.md), plus half a
20 Hz tick of zero-order hold. The daemon commands, per level axis,
    v_cmd = v_des + k (v_des - v_meas),  v_des = ff + C(s) e,  C = Kp + Ki/s + Kd s
(mission/guidance.rs, k = mission.velocity_feedback_gain), with the position error e = -x seen
`Le` late (what the capture-time prediction leaves) and the velocity `Lv` late (telemetry). With
the loop broken at the plant input:
    L(s) = P(s) [ (1 + k) C(s) e^{-s Le} / s + k e^{-s Lv} ].
Prints the phase margin at the first gain crossover and the gain margin at the first -180 deg
phase crossing. Pure Python (cmath), no dependencies:
    scripts/loop-margin.py [--kp 3.5 --ki 4 --kd 0.6] [--k 0 0.5 1 2 4.3] [--plant-delay 0.15]
"""
import argparse
import cmath
import math


def loop(s, a):
    p = a.gain * cmath.exp(-s * (a.plant_delay + a.zoh)) / (a.tau * s + 1)
    c = a.kp + a.ki / s + a.kd * s
    return p * ((1 + a.k) * c * cmath.exp(-s * a.le) / s + a.k * cmath.exp(-s * a.lv))


def margins(a):
    n, w0, w1 = 40000, 0.02, 60.0
    pm = gm = wc = wg = None
    last = None
    phase = None
    for i in range(n + 1):
        w = w0 * (w1 / w0) ** (i / n)
        v = loop(1j * w, a)
        ang = cmath.phase(v)
        if phase is None:
            # At the lowest frequency the loop is (1 + k) Ki / s^2 (or Kp / s): -180 or -90 deg.
            phase = ang - 2 * math.pi if ang > 0 else ang
        else:
            d = ang - last[2]
            d -= 2 * math.pi * round(d / (2 * math.pi))
            phase += d
        mag = abs(v)
        if last is not None:
            if pm is None and last[1] >= 1.0 > mag:
                pm, wc = 180.0 + math.degrees(phase), w
            if gm is None and last[3] > -math.pi >= phase:
                gm, wg = -20 * math.log10(mag), w
        last = (w, mag, ang, phase)
    return pm, wc, gm, wg


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--kp", type=float, default=3.5)
    ap.add_argument("--ki", type=float, default=4.0)
    ap.add_argument("--kd", type=float, default=0.6)
    ap.add_argument("--k", type=float, nargs="+", default=[0.0, 0.5, 1.0, 2.0, 4.3])
    ap.add_argument("--gain", type=float, default=0.8)
    ap.add_argument("--tau", type=float, default=0.6)
    ap.add_argument("--plant-delay", type=float, nargs="+", default=[0.1, 0.15, 0.2])
    ap.add_argument("--zoh", type=float, default=0.025, help="half a 20 Hz tick, s")
    ap.add_argument("--le", type=float, default=0.05, help="position error delay left after prediction, s")
    ap.add_argument("--lv", type=float, default=0.05, help="velocity telemetry delay, s")
    a = ap.parse_args()
    print(f"Kp {a.kp} Ki {a.ki} Kd {a.kd}; plant K {a.gain} tau {a.tau} s; zoh {a.zoh} s, Le {a.le} s, Lv {a.lv} s")
    print("| plant delay s | k_v | phase margin | at rad/s | gain margin | at rad/s |")
    print("|---|---|---|---|---|---|")
    for L in a.plant_delay:
        for k in a.k:
            b = argparse.Namespace(**{**vars(a), "k": k, "plant_delay": L})
            pm, wc, gm, wg = margins(b)
            f = lambda x, d=1: "-" if x is None else f"{x:.{d}f}"
            print(f"| {L} | {k} | {f(pm)}° | {f(wc, 2)} | {f(gm)} dB | {f(wg, 2)} |")


if __name__ == "__main__":
    main()
