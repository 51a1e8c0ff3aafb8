#!/usr/bin/env python3
"""The table of a landing campaign (`scripts/px4-campaign.sh`): PX4 SIH beside the mock.

    python3 scripts/campaign-table.py PX4_DIR [MOCK_DIR]

Per flight directory (<boat>-<frames|landing-target>-s<seed>):
- error: the true landing error at first contact, m (PX4: the bridge's touchdown JSON, from
  PX4's ground truth; mock: the demo's report);
- landed: the bridge's verdict `success` / the mock's touchdown_success with error <= 0.30 m;
- tilt: the largest tilt of the daemon's attitude (roll, pitch in controller.csv) from the
  mission start (the first row not `idle`) to the first contact: the first row with the
  daemon's height at most 0.02 m, or unknown right after it was below 0.2 m (the range under
  its minimum on the deck), or the daemon's Touchdown, whichever comes first (after contact the
  SITL's still ground cannot carry the drone along with the bridge's moving deck: it drags and
  tips, an artefact of the bridge);
- time: the same span, s, on the daemon's clock (the same measure on both sides);
- seen: the daemon's own horizontal error at its last valid target before Touchdown, m (what the
  daemon believed; error minus this is what the estimate did not see).
After the table, per side: the mean time in Align, in Land above and below 0.6 m, and how many
flights went back from Land to Align; for PX4, how fast its boot clock ran against this
machine's in each flight (the daemon's fitted skew in the flight's status.json): a lockstep SIH
on a machine that cannot keep its pace runs slow, and every dynamic of the vehicle with it, so a
flight with its clock more than 2 % off is named (its figures are not PX4's but a slowed PX4's).
Only the standard library: runs on any Python 3.
"""
import csv
import glob
import json
import math
import os
import statistics
import sys

BOATS = [("static", "static"), ("linear-1.0", "1 m/s"), ("linear-2.0", "2 m/s"),
         ("circular-0.1-0.2", "circling 0.1 m/s, 0.2 rad/s")]
CAMERAS = [("frames", "rendered frames"), ("landing-target", "LANDING_TARGET")]


def csv_figures(path):
    """(max tilt deg, time s, last seen error m) from a daemon controller.csv, or Nones."""
    if not os.path.exists(path):
        return None, None, None
    start = end = None
    tilt = 0.0
    seen = None
    last_h = None
    with open(path) as f:
        for row in csv.DictReader(f):
            phase = row["phase"]
            t = float(row["time_s"])
            if start is None:
                if phase in ("idle", ""):
                    continue
                start = t
            h = float(row["height_m"]) if row["height_m"] else None
            contact = (h is not None and h <= 0.02) or (h is None and last_h is not None and last_h < 0.2)
            if phase == "touchdown" or (phase == "land" and contact):
                end = t
                break
            last_h = h if h is not None else last_h
            if phase == "abort":
                break
            try:
                r, p = float(row["roll_rad"]), float(row["pitch_rad"])
                tilt = max(tilt, math.degrees(math.acos(max(-1.0, min(1.0, math.cos(r) * math.cos(p))))))
            except ValueError:
                pass
            if row["target_valid"] == "1" and row["horizontal_error_m"]:
                seen = float(row["horizontal_error_m"])
    if start is None or end is None:
        return (tilt if start is not None else None), None, seen
    return tilt, end - start, seen


def phase_times(path):
    """(Align s, Land above 0.6 m s, Land below s, Land -> Align back-edges) to the Touchdown."""
    out = [0.0, 0.0, 0.0, 0]
    if not os.path.exists(path):
        return None
    with open(path) as f:
        prev = None
        for row in csv.DictReader(f):
            t = float(row["time_s"])
            dt = 0.0 if prev is None else t - prev
            prev = t
            if row["phase"] == "touchdown":
                break
            if row["phase"] == "align":
                out[0] += dt
            elif row["phase"] == "land":
                low = bool(row["height_m"]) and float(row["height_m"]) < 0.6
                out[2 if low else 1] += dt
            if "land>align" in row["transition"]:
                out[3] += 1
    return out


def phases_line(name, paths):
    ph = [p for p in (phase_times(x) for x in paths) if p]
    if not ph:
        return
    m = [statistics.mean(p[i] for p in ph) for i in range(3)]
    back = sum(1 for p in ph if p[3])
    print(f"{name}: Align {m[0]:.1f} s, Land above 0.6 m {m[1]:.1f} s, below {m[2]:.1f} s (means); "
          f"{back} of {len(ph)} flights went back from Land to Align")


def px4_flight(d):
    td = None
    try:
        with open(os.path.join(d, "bridge.out")) as f:
            for line in f:
                if '"verdict"' in line:
                    td = json.loads(line)
                    break
    except OSError:
        pass
    tilt, time_s, seen = csv_figures(os.path.join(d, "bl", "logs", "controller.csv"))
    if td is None:
        return dict(landed=False, error=None, tilt=tilt, time=time_s, seen=seen, why="no touchdown")
    return dict(landed=td["verdict"] == "success", error=td["touchdown"]["error_m"], tilt=tilt,
                time=time_s, seen=seen, why=td["verdict"])


def mock_flight(d):
    tilt, time_s, seen = csv_figures(os.path.join(d, "keep", "logs", "controller.csv"))
    try:
        with open(os.path.join(d, "demo.json")) as f:
            rep = json.loads(f.read().strip().splitlines()[-1])
    except (OSError, ValueError, IndexError):
        return dict(landed=False, error=None, tilt=tilt, time=time_s, seen=seen, why="no report")
    ok = bool(rep.get("success")) and rep["landing_error_m"] <= 0.30
    return dict(landed=ok, error=rep["landing_error_m"], tilt=tilt, time=time_s, seen=seen,
                why="success" if ok else "failed")


def flights(root, read, boat, cam):
    out = []
    for d in sorted(glob.glob(os.path.join(root, f"{boat}-{cam}-s*"))):
        out.append((os.path.basename(d), read(d)))
    return out


def cell(fl):
    n = len(fl)
    landed = sum(1 for _, f in fl if f["landed"])
    errs = [f["error"] for _, f in fl if f["error"] is not None]
    tilts = [f["tilt"] for _, f in fl if f["tilt"] is not None]
    times = [f["time"] for _, f in fl if f["time"] is not None]
    return dict(
        n=n, landed=landed,
        err=statistics.mean(errs) if errs else None, err_max=max(errs) if errs else None,
        tilt=max(tilts) if tilts else None, time=statistics.mean(times) if times else None,
        seen=statistics.mean([f["seen"] for _, f in fl if f["seen"] is not None] or [math.nan]))


def fmt(c):
    if c["n"] == 0:
        return "– | – | – | –"
    e = "–" if c["err"] is None else f"{c['err']:.3f} ({c['err_max']:.3f}) m"
    t = "–" if c["tilt"] is None else f"{c['tilt']:.1f}°"
    s = "–" if c["time"] is None else f"{c['time']:.1f} s"
    return f"{c['landed']}/{c['n']}, {e} | {t} | {s} | {c['seen']:.3f} m"


def ratio(a, b):
    return "–" if a is None or b is None or b == 0 else f"{a / b:.2f}"


def main():
    if len(sys.argv) not in (2, 3):
        sys.exit(__doc__)
    px4 = sys.argv[1]
    mock = sys.argv[2] if len(sys.argv) == 3 else None
    head = "| boat, camera path | PX4: landed, mean error (max) | max tilt | time | seen |"
    if mock:
        head += " mock: landed, mean error (max) | max tilt | time | seen | mock / PX4: error, time, tilt |"
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    all_p, all_m = [], []
    for boat, bname in BOATS:
        for cam, cname in CAMERAS:
            p = flights(px4, px4_flight, boat, cam)
            all_p += p
            line = f"| {bname}, {cname} | {fmt(cell(p))} |"
            if mock:
                m = flights(mock, mock_flight, boat, cam)
                all_m += m
                cp, cm = cell(p), cell(m)
                line += (f" {fmt(cm)} | {ratio(cm['err'], cp['err'])}, {ratio(cm['time'], cp['time'])}, "
                         f"{ratio(cm['tilt'], cp['tilt'])} |")
            print(line)
    cp = cell(all_p)
    line = f"| **all {cp['n']}** | {fmt(cp)} |"
    if mock:
        cm = cell(all_m)
        line += (f" {fmt(cm)} | {ratio(cm['err'], cp['err'])}, {ratio(cm['time'], cp['time'])}, "
                 f"{ratio(cm['tilt'], cp['tilt'])} |")
    print(line)
    print()
    phases_line("PX4", sorted(glob.glob(os.path.join(px4, "*", "bl", "logs", "controller.csv"))))
    if mock:
        phases_line("mock", sorted(glob.glob(os.path.join(mock, "*", "keep", "logs", "controller.csv"))))
    skews = []
    for d in sorted(glob.glob(os.path.join(px4, "*"))):
        try:
            with open(os.path.join(d, "status.json")) as f:
                ppm = json.load(f)["status"]["link"]["clock_skew_ppm"]
        except (OSError, ValueError, KeyError, TypeError):
            continue
        # skew = d(daemon - boot)/d(boot): the boot clock's rate against ours is 1 / (1 + skew).
        skews.append((os.path.basename(d), 1.0 / (1.0 + ppm * 1e-6)))
    if skews:
        rates = [r for _, r in skews]
        print(f"PX4's boot clock against this machine's: {min(rates):.4f}–{max(rates):.4f} of real time "
              f"({len(rates)} flights)")
        for name, r in skews:
            if abs(r - 1.0) > 0.02:
                print(f"note: {name}: PX4 ran at {r:.3f} of real time", file=sys.stderr)
    for name, f in all_p + all_m:
        if not f["landed"] or f["error"] is None or f["error"] >= 0.10 or (f["tilt"] or 0) > 30:
            print(f"note: {name}: {f['why']}, error {f['error']}, tilt {f['tilt']}", file=sys.stderr)


if __name__ == "__main__":
    main()
