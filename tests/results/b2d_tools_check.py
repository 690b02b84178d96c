#!/usr/bin/python3
"""Bench2Drive's merge and efficiency/smoothness rules, reimplemented from their documented
behaviour (/work/shared/spec/bench2drive_scoring.md sections 6.2, 6.4, 6.5), to check what
`criticvla export b2d` writes. Not Bench2Drive's code.

usage: b2d_tools_check.py FOLDER [METRIC_DIR]
  FOLDER holds leaderboard checkpoint files (*.json; names containing "merged.json" skipped).
  Prints one JSON object: driving_score (sum of score_composed / 220), success_rate (fraction,
  / 220), eval_num, records_sorted (route ids, descending as strings), and with METRIC_DIR the
  efficiency (mean over routes with min-speed entries of their mean value <= 1000) and comfort
  (mean over all routes of the fraction of 20-sample blocks whose six smoothed signals stay
  strictly inside the bounds; SciPy's savgol_filter, window 7, order 2, spacing 0.1 s).
"""
import glob
import json
import os
import re
import sys

import numpy as np
from scipy.signal import savgol_filter

BOUNDS = {  # (low, high), strict
    "lon_acc": (-4.05, 2.40), "lat_acc": (-4.89, 4.89), "mag_jerk": (-8.37, 8.37),
    "lon_jerk": (-4.13, 4.13), "yaw_acc": (-1.93, 1.93), "yaw_rate": (-0.95, 0.95),
}


def success(rec):
    if rec["status"] not in ("Completed", "Perfect"):
        return False
    return all(not v for k, v in rec["infractions"].items() if k != "min_speed_infractions")


def merge(folder):
    recs = []
    for path in glob.glob(os.path.join(folder, "*.json")):
        if "merged.json" in path:
            continue
        with open(path) as f:
            for r in json.load(f)["_checkpoint"]["records"]:
                del r["index"]  # every checkpoint record has one (KeyError otherwise, as the tool)
                recs.append(r)
    recs.sort(key=lambda r: r["route_id"], reverse=True)
    return recs


def block_ok(a, fwd, right, w):
    n = len(a)
    win = min(7, n)
    # phase unwrap with period 2 pi on the raw values (numpy rounds half to even)
    adj = np.zeros_like(w)
    adj[1:] = np.cumsum(np.round(np.diff(w) / (2 * np.pi)))
    w = w - 2 * np.pi * adj
    lon = np.sum(a * fwd, axis=1)
    lat = np.sum(a * right, axis=1)
    mag = np.hypot(a[:, 0], a[:, 1])
    sg = lambda x, d=0: savgol_filter(x, window_length=win, polyorder=2, deriv=d, delta=0.1)
    lon_s, mag_s = sg(lon), sg(mag)
    sig = {"yaw_acc": sg(w), "yaw_rate": sg(w), "lon_acc": lon_s, "lat_acc": sg(lat),
           "mag_jerk": sg(mag_s, 1), "lon_jerk": sg(lon_s, 1)}
    return all(np.all((sig[k] > lo) & (sig[k] < hi)) for k, (lo, hi) in BOUNDS.items())


def route_comfort(frames):
    a = np.array([f["acceleration"][:2] for f in frames], dtype=float)
    fwd = np.array([f["forward_vector"][:2] for f in frames], dtype=float)
    right = np.array([f["right_vector"][:2] for f in frames], dtype=float)
    w = np.array([f["angular_velocity"][2] for f in frames], dtype=float)
    for key in ("location", "rotation"):  # read by the tool, unused: must exist
        assert all(len(f[key]) == 3 for f in frames)
    if len(frames) <= 20:
        return 1.0 if block_ok(a, fwd, right, w) else 0.0
    res = [block_ok(a[i:i + 20], fwd[i:i + 20], right[i:i + 20], w[i:i + 20])
           for i in range(0, len(frames) - 19, 20)]
    return sum(res) / len(res)


def main():
    recs = merge(sys.argv[1])
    out = {"driving_score": sum(r["scores"]["score_composed"] for r in recs) / 220,
           "success_rate": sum(success(r) for r in recs) / 220, "eval_num": len(recs),
           "records_sorted": [r["route_id"] for r in recs]}
    if len(sys.argv) > 2:
        eff, comfort = [], []
        for r in recs:
            with open(os.path.join(sys.argv[2], r["save_name"], "metric_info.json")) as f:
                frames = list(json.load(f).values())  # file order
            comfort.append(route_comfort(frames))
            vals = [float(re.search(r"\b\d+\.?\d*%", m).group()[:-1]) for m in r["infractions"]["min_speed_infractions"]]
            vals = [v for v in vals if v <= 1000]
            if r["infractions"]["min_speed_infractions"]:
                eff.append(sum(vals) / len(vals))
        out["efficiency"] = sum(eff) / len(eff) if eff else None
        out["comfort"] = sum(comfort) / len(comfort) if comfort else None
    print(json.dumps(out))


if __name__ == "__main__":
    main()
