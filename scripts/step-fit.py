#!/usr/bin/env python3
"""Fit the autopilot's horizontal velocity response from daemon flight logs, and the loop margins.

Reads the daemon's per-tick `controller.csv` (20 Hz). The commanded velocity (sp_vx_mps,
sp_vy_mps: level frame, x forward, y right) is rotated to NED by the logged yaw and held between
ticks; the model is, per NED axis, a first-order lag with gain K, time constant tau and pure
delay d:
    dv/dt = (K v_sp(t - d) - v) / tau.
It is simulated exactly on the logged setpoint sequence, starting each run of fitted rows at the
logged velocity, and compared with the logged vn_mps, ve_mps. The fitted rows are those with
phase align or land, offboard 1 and height_m (above the deck) at least 0.3 m: on or near the
deck the drone cannot follow the setpoint (runs split there and at gaps over 0.2 s). K is solved
in closed form (least squares, unbounded) for every (tau, d) of a grid (d 0..0.3 s by 0.05, tau
0.1..2 s by 0.05), then (tau, d) are refined by pattern search (d up to 0.5 s, tau 0.1..2 s).

Caveats: the logged velocity is the autopilot's estimate (EKF2 on PX4), as the daemon last
received it, not the true velocity; d therefore includes telemetry and tick latency (which
loop-margin.py counts again as Lv). The data are closed-loop: a disturbance the controller answers
(gusts) correlates the setpoint with the residual and biases the fit, most on small commands.

Prints per file and pooled per group: K, tau, d, the rms residual, the rms of the logged velocity
and the variance explained; the pooled fits' response to a 2 m/s step beside PX4 SIH's measured
one (ARCHITECTURE.md); and the phase and gain margins of the horizontal loop with each pooled
fit as the plant, computed by scripts/loop-margin.py's `margins` (its zoh, Le and Lv defaults),
for the gains logged in the files and for loop-margin.py's default gains. Files before any
--label form the group "all". Standard library only:
    scripts/step-fit.py --label px4 /tmp/camp/px4/*/bl/logs/controller.csv \\
                        --label mock /tmp/camp/mock/*/keep/logs/controller.csv [--k 0 1 2]
"""
import argparse
import bisect
import collections
import csv
import importlib.util
import math
import os
import sys
from pathlib import Path

spec = importlib.util.spec_from_file_location("loop_margin", Path(__file__).with_name("loop-margin.py"))
loop_margin = importlib.util.module_from_spec(spec)
spec.loader.exec_module(loop_margin)

COLUMNS = ["time_s", "phase", "offboard", "yaw_rad", "vn_mps", "ve_mps", "sp_vx_mps", "sp_vy_mps", "height_m", "kp", "ki", "kd"]
FIT_PHASES = {"align", "land"}
MIN_HEIGHT_M = 0.3
MAX_GAP_S = 0.2
D_GRID = [0.05 * i for i in range(7)]
TAU_GRID = [0.1 + 0.05 * i for i in range(39)]
D_BOUNDS, TAU_BOUNDS = (0.0, 0.5), (0.1, 2.0)
# loop-margin.py's defaults: its gains (version 1's tuned_sim), its nominal plant and its delays.
LOOP_MARGIN_GAINS = (3.5, 4.0, 0.6)
NOMINAL_PLANT = (0.8, 0.6, 0.15)
ZOH_S, LE_S, LV_S = 0.025, 0.05, 0.05
STEP_MPS = 2.0
# ARCHITECTURE.md: PX4 SIH's measured 2 m/s step.
SIH_STEP = {0.29: "0.2", 0.69: "1.0", 1.0: "1.25-1.27", 2.0: "1.53", 3.0: "1.59"}

Flight = collections.namedtuple("Flight", "name sp_t sp_ned segments gains")
Fit = collections.namedtuple("Fit", "gain tau delay rows rms_residual rms_velocity explained")


def read_flight(path, name):
    """The flight's NED setpoint history and its runs of fitted rows (t, vn, ve)."""
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            sys.exit(f"{path}: missing column {', '.join(missing)}")
        rows = list(reader)
    sp_t, sp_ned, segments, gains = [], [], [], collections.Counter()
    run, last_t = [], None
    for r in rows:
        t = float(r["time_s"])
        if r["yaw_rad"] == "" or r["sp_vx_mps"] == "":
            continue
        yaw, sx, sy = float(r["yaw_rad"]), float(r["sp_vx_mps"]), float(r["sp_vy_mps"])
        sp_t.append(t)
        sp_ned.append((math.cos(yaw) * sx - math.sin(yaw) * sy, math.sin(yaw) * sx + math.cos(yaw) * sy))
        fitted = (r["phase"] in FIT_PHASES and r["offboard"] == "1" and r["vn_mps"] != "" and r["ve_mps"] != ""
                  and r["height_m"] != "" and float(r["height_m"]) >= MIN_HEIGHT_M)
        if run and (not fitted or t - last_t > MAX_GAP_S):
            segments.append(run)
            run = []
        if fitted:
            run.append((t, float(r["vn_mps"]), float(r["ve_mps"])))
            gains[(float(r["kp"]), float(r["ki"]), float(r["kd"]))] += 1
        last_t = t
    if run:
        segments.append(run)
    return Flight(name, sp_t, sp_ned, [s for s in segments if len(s) >= 2], gains)


def sums(flight, tau, delay):
    """Least-squares sums over the fitted rows: y.y, y.r, r.r, with y the model's zero-state
    response to the delayed, held setpoint (K = 1) and r the logged velocity minus its free decay."""
    syy = syr = srr = 0.0
    ts, us = flight.sp_t, flight.sp_ned
    for seg in flight.segments:
        t0, vn0, ve0 = seg[0]
        j = max(bisect.bisect_right(ts, t0 - delay) - 1, 0)
        t, yn, ye = t0, 0.0, 0.0
        for te, vn, ve in seg:
            while j + 1 < len(ts) and ts[j + 1] + delay < te:
                a = math.exp((t - ts[j + 1] - delay) / tau)
                yn, ye = us[j][0] + (yn - us[j][0]) * a, us[j][1] + (ye - us[j][1]) * a
                t, j = ts[j + 1] + delay, j + 1
            a = math.exp((t - te) / tau)
            yn, ye = us[j][0] + (yn - us[j][0]) * a, us[j][1] + (ye - us[j][1]) * a
            t = te
            free = math.exp((t0 - te) / tau)
            rn, re = vn - vn0 * free, ve - ve0 * free
            syy += yn * yn + ye * ye
            syr += yn * rn + ye * re
            srr += rn * rn + re * re
    return syy, syr, srr


def solve(total):
    """(K, sum of squared residuals) for summed sums."""
    syy, syr, srr = total
    gain = syr / syy if syy > 0 else 0.0
    return gain, srr - gain * syr


def add(a, b):
    return tuple(x + y for x, y in zip(a, b))


def fit(flights, grid):
    """Fit K, tau, d to the flights pooled; `grid` holds each flight's sums per (tau, d)."""
    def cost(tau, delay):
        total = (0.0, 0.0, 0.0)
        for f in flights:
            total = add(total, grid[f.name][(tau, delay)] if (tau, delay) in grid[f.name] else sums(f, tau, delay))
        return solve(total)[1]

    best = min((cost(tau, d), tau, d) for tau in TAU_GRID for d in D_GRID)
    step_tau, step_d = 0.025, 0.025
    while step_tau > 1e-3:
        moves = [(step_tau, 0), (-step_tau, 0), (0, step_d), (0, -step_d)]
        tries = [(best[1] + a, best[2] + b) for a, b in moves]
        tries = [(tau, d) for tau, d in tries if TAU_BOUNDS[0] <= tau <= TAU_BOUNDS[1] and D_BOUNDS[0] <= d <= D_BOUNDS[1]]
        better = min([(cost(tau, d), tau, d) for tau, d in tries] + [best])
        if better < best:
            best = better
        else:
            step_tau, step_d = step_tau / 2, step_d / 2
    sse, tau, delay = best
    total = (0.0, 0.0, 0.0)
    for f in flights:
        total = add(total, sums(f, tau, delay))
    gain = solve(total)[0]
    values = [(vn, ve) for f in flights for seg in f.segments for _, vn, ve in seg]
    n = len(values)
    mean = [sum(v[i] for v in values) / n for i in (0, 1)]
    spread = sum((v[i] - mean[i]) ** 2 for v in values for i in (0, 1))
    rms_v = math.sqrt(sum(v[0] ** 2 + v[1] ** 2 for v in values) / (2 * n))
    return Fit(gain, tau, delay, n, math.sqrt(max(sse, 0.0) / (2 * n)), rms_v, 1 - sse / spread)


def step(fit_, t):
    """The fitted model's velocity at t after a STEP_MPS step at 0, from rest."""
    return 0.0 if t <= fit_.delay else STEP_MPS * fit_.gain * (1 - math.exp(-(t - fit_.delay) / fit_.tau))


def short_names(paths):
    """Each path with the parts all paths share at the start and the end dropped."""
    parts = [Path(p).parts for p in paths]
    if len(parts) == 1:
        return [Path(paths[0]).parent.name or paths[0]]
    head = len(os.path.commonprefix(parts))
    tail = len(os.path.commonprefix([p[::-1] for p in parts]))
    return ["/".join(p[head:len(p) - tail]) or str(Path(*p)) for p in parts]


def parse_groups(argv):
    """[--label NAME] FILE... groups, in order; files before any label go to 'all'."""
    groups, label = {}, "all"
    it = iter(argv)
    for arg in it:
        if arg == "--label":
            label = next(it, None)
            if label is None:
                sys.exit("--label needs a name")
        else:
            groups.setdefault(label, []).append(arg)
    return groups


def row(name, f):
    return (f"| {name} | {f.rows} | {f.gain:.3f} | {f.tau:.3f} | {f.delay:.3f} | {f.rms_residual:.3f} "
            f"| {f.rms_velocity:.3f} | {100 * f.explained:.1f} % |")


def main():
    ap = argparse.ArgumentParser(usage="%(prog)s [--k K ...] [--label NAME] FILE... [--label NAME FILE...]",
                                 description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--k", type=float, nargs="+", default=[1.0], help="velocity feedback gains k_v (default: the daemon's 1.0)")
    args, rest = ap.parse_known_args()
    groups = parse_groups(rest)
    if not groups:
        ap.error("no files")
    pooled, logged_gains = {}, collections.Counter()
    for label, paths in groups.items():
        flights = [read_flight(p, n) for p, n in zip(paths, short_names(paths))]
        flights = [f for f in flights if f.segments]
        if not flights:
            sys.exit(f"{label}: no rows with phase align/land, offboard 1 and height >= {MIN_HEIGHT_M} m")
        grid = {f.name: {(tau, d): sums(f, tau, d) for tau in TAU_GRID for d in D_GRID} for f in flights}
        print(f"## {label}: {len(flights)} files, K tau d fitted on phase align/land, offboard 1, height >= {MIN_HEIGHT_M} m")
        print("| file | rows | K | tau s | d s | rms residual m/s | rms v m/s | variance explained |")
        print("|---|---|---|---|---|---|---|---|")
        for f in flights:
            print(row(f.name, fit([f], grid)))
            logged_gains.update(f.gains)
        pooled[label] = fit(flights, grid)
        print(row("pooled", pooled[label]) + "\n")

    print(f"## Response to a {STEP_MPS} m/s step, m/s")
    print("| t s | " + " | ".join(pooled) + " | PX4 SIH measured |")
    print("|---" * (len(pooled) + 2) + "|")
    for t, sih in SIH_STEP.items():
        print(f"| {t} | " + " | ".join(f"{step(f, t):.2f}" for f in pooled.values()) + f" | {sih} |")

    plants = {"nominal (loop-margin.py)": NOMINAL_PLANT, **{k: (f.gain, f.tau, f.delay) for k, f in pooled.items()}}
    gain_sets = [(g, "logged") for g in logged_gains] + [(LOOP_MARGIN_GAINS, "loop-margin.py default")]
    print(f"\n## Horizontal loop margins (zoh {ZOH_S} s, Le {LE_S} s, Lv {LV_S} s)")
    print("| plant | K tau d | Kp Ki Kd | k_v | phase margin | at rad/s | gain margin | at rad/s |")
    print("|---|---|---|---|---|---|---|---|")
    fmt = lambda x, d=1: "-" if x is None else f"{x:.{d}f}"
    for name, (gain, tau, delay) in plants.items():
        for (kp, ki, kd), source in gain_sets:
            for k in args.k:
                a = argparse.Namespace(kp=kp, ki=ki, kd=kd, k=k, gain=gain, tau=tau, plant_delay=delay, zoh=ZOH_S, le=LE_S, lv=LV_S)
                pm, wc, gm, wg = loop_margin.margins(a)
                print(f"| {name} | {gain:.2f} {tau:.2f} {delay:.2f} | {kp:g} {ki:g} {kd:g} ({source}) | {k:g} "
                      f"| {fmt(pm)}° | {fmt(wc, 2)} | {fmt(gm)} dB | {fmt(wg, 2)} |")


if __name__ == "__main__":
    main()
