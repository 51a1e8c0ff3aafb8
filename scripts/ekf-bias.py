#!/usr/bin/env python3
"""How far PX4's EKF2 estimate is off the truth, from PX4 SITL flight logs (.ulg).

PX4 SIH logs both its estimate (`vehicle_local_position`) and the simulator's truth
(`vehicle_local_position_groundtruth`) on one clock. For every truth sample with the vehicle at
least 0.5 m up (z < -0.5) it takes the newest estimate and, per horizontal axis:
  - the velocity error b = v_est - v_true: its rms (pooled over files and both axes), and the
    rms of its change over 0.1, 0.25, 0.5, 1 and 2 s (the structure function), beside the world
    model's closed form (hil/src/world/sensors.rs, `bias_increment_sigma_mps`) for --sigma and
    --omega;
  - the position error's spread about its per-file mean;
  - |d(pos error)/dt - mean b| over 0.5 s windows (what an observer of the estimate sees as
    |Delta pos / Delta t - vel|), per axis.
With --vertical it also fits, per file, the horizontal velocity error against the true vertical
speed low-passed over --lag seconds (b = a + c * lowpass(v_z), least squares per axis) and prints
each file's c and the median (the world's `telemetry.velocity_bias_vertical_coupling` is its
norm).
It also prints the vertical velocity error (v_z est - v_z true): its rms up there, and its rms and
per-file mean between 0.05 and 1 m up (the final descent; the world gives the vertical half the
horizontal bias's sigma, `telemetry.velocity_bias_sigma_mps`).
Needs numpy and pyulog (`pip install pyulog`); PX4 writes the logs under its run directory
(log/DATE/*.ulg). Usage:
    scripts/ekf-bias.py RUN/px4/log/*/*.ulg [--sigma 0.23 --omega 0.75] [--vertical --lag 0.5]
"""
import argparse
import math

import numpy as np
from pyulog import ULog

LAGS = (0.1, 0.25, 0.5, 1.0, 2.0)


def model(sigma, omega, lag):
    x = omega * lag
    return math.sqrt(max(0.0, 2 * sigma * sigma * (1 - (1 + x) * math.exp(-x))))


def lowpass(t, x, tau):
    y = np.zeros_like(x)
    for k in range(1, len(x)):
        dt = t[k] - t[k - 1]
        a = 1.0 - math.exp(-dt / tau) if tau > 0 else 1.0
        y[k] = y[k - 1] + a * (x[k] - y[k - 1])
    return y


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("logs", nargs="+")
    ap.add_argument("--sigma", type=float, default=0.23, help="the model's stationary sigma, m/s")
    ap.add_argument("--omega", type=float, default=0.75, help="the model's natural frequency, rad/s")
    ap.add_argument("--vertical", action="store_true", help="fit the error against the vertical speed")
    ap.add_argument("--lag", type=float, default=0.5, help="the vertical speed's low-pass, s")
    a = ap.parse_args()
    b2, inc, pos, dis, coupling = [], {lag: [] for lag in LAGS}, [], [], []
    vz_air, vz_low, vz_low_mean = [], [], []
    for f in a.logs:
        u = ULog(f, ["vehicle_local_position", "vehicle_local_position_groundtruth"])
        d = {x.name: x.data for x in u.data_list}
        if "vehicle_local_position_groundtruth" not in d:
            print(f"{f}: no ground truth logged (not SIH?), skipped")
            continue
        est, gt = d["vehicle_local_position"], d["vehicle_local_position_groundtruth"]
        i = np.clip(np.searchsorted(est["timestamp"], gt["timestamp"]), 0, len(est["timestamp"]) - 1)
        t = gt["timestamp"] / 1e6
        air = gt["z"] < -0.5
        if a.vertical and air.sum() > 50:
            vz = lowpass(t, gt["vz"], a.lag)[air]
            fit = np.c_[np.ones_like(vz), vz]
            c = [np.linalg.lstsq(fit, (est[v][i] - gt[v])[air], rcond=None)[0][1] for v in ("vx", "vy")]
            coupling.append(c)
            print(f"{f}: {c[0]:+.2f} {c[1]:+.2f} m/s per m/s of vertical speed (north, east)")
        bz = est["vz"][i] - gt["vz"]
        vz_air += list(bz[air])
        low = (gt["z"] > -1.0) & (gt["z"] < -0.05)
        if low.sum() > 10:
            vz_low += list(bz[low])
            vz_low_mean.append(float(np.mean(bz[low])))
        for p, v in (("x", "vx"), ("y", "vy")):
            b = est[v][i] - gt[v]
            dp = est[p][i] - gt[p]
            b2 += list(b[air] ** 2)
            pos.append(np.std(dp[air]))
            for lag in LAGS:
                j = np.searchsorted(t, t + lag)
                ok = j < len(t)
                k, j = np.arange(len(t))[ok], j[ok]
                m = air[k] & air[j]
                inc[lag] += list((b[j] - b[k])[m])
                if lag == 0.5:
                    rate = (dp[j] - dp[k]) / (t[j] - t[k])
                    mean_b = np.array([b[x : y + 1].mean() for x, y in zip(k, j)])
                    dis += list((rate - mean_b)[m])
    if not b2:
        return
    print(f"{len(a.logs)} logs; velocity error rms per axis {math.sqrt(np.mean(b2)):.3f} m/s")
    print("its change over   " + "  ".join(f"{lag:>5} s" for lag in LAGS))
    print("  PX4             " + "  ".join(f"{np.std(inc[lag]):7.3f}" for lag in LAGS))
    print(f"  model s={a.sigma} w={a.omega} " + "  ".join(f"{model(a.sigma, a.omega, lag):7.3f}" for lag in LAGS))
    print(f"position error spread per axis: median {np.median(pos):.3f} m")
    print(f"|d(pos error)/dt - velocity error| over 0.5 s, rms per axis: {np.std(dis):.3f} m/s")
    if vz_air:
        print(f"vertical velocity error rms {math.sqrt(np.mean(np.square(vz_air))):.3f} m/s (0.5 m up and more)")
    if vz_low:
        m = ", ".join(f"{x:+.2f}" for x in vz_low_mean)
        print(f"  0.05-1 m up: rms {math.sqrt(np.mean(np.square(vz_low))):.3f} m/s; mean per file (+ = down) {m}")
    if coupling:
        c = np.median(np.array(coupling), axis=0)
        print(f"vertical coupling (low-pass {a.lag} s), median of {len(coupling)} files: ({c[0]:+.2f}, {c[1]:+.2f}), norm {math.hypot(*c):.2f}")


if __name__ == "__main__":
    main()
