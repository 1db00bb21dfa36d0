#!/usr/bin/env python3
"""The OpenCV monocular VO of the tutorial vobench grew from, as the peer `vobench bench`
compares itself with. Run with the project venv:

    .venv/bin/python bench/opencv_vo.py SEQUENCE_DIR --out est.tum [--scale gt|none] [--json FILE]

Pipeline (exactly the tutorial's): ORB_create(nfeatures=1500); BFMatcher(NORM_HAMMING,
crossCheck=True); matches sorted by distance, the best third kept (at least 8);
findEssentialMat(RANSAC, prob=0.999, threshold=1.0); recoverPose; poses chained frame to frame.

recoverPose gives x2 = R x1 + t (frame k-1 -> frame k); the camera pose is chained as
T_w_k = T_w_{k-1} * [R|t]^-1. Monocular VO has no scale: with `--scale gt` each step's length
is taken from the ground truth (the scale source both pipelines get in `vobench bench`), with
`--scale none` every step has length 1.

Reads the KITTI odometry layout (image_0/, calib.txt, times.txt, poses.txt) and the EuRoC layout
([mav0/]cam0/data/*.png, cam0/sensor.yaml, state_groundtruth_estimate0/data.csv). Writes the
trajectory (TUM, camera poses) and prints / writes timing: ms per frame mean and p99, fps.
"""

import argparse
import json
import os
import re
import sys
import time

import cv2
import numpy as np


def read_kitti(d):
    with open(os.path.join(d, "calib.txt")) as f:
        p0 = next(l for l in f if l.startswith("P0:")).split()[1:]
    p = np.array([float(x) for x in p0]).reshape(3, 4)
    k = p[:, :3]
    files = sorted(os.listdir(os.path.join(d, "image_0")))
    files = [os.path.join(d, "image_0", f) for f in files if f.endswith(".png")]
    tp = os.path.join(d, "times.txt")
    times = [float(l) for l in open(tp) if l.strip()] if os.path.exists(tp) else [0.1 * i for i in range(len(files))]
    gt = None
    pp = os.path.join(d, "poses.txt")
    if os.path.exists(pp):
        gt = [np.array([float(x) for x in l.split()]).reshape(3, 4)[:, 3] for l in open(pp) if l.strip()]
    return k, None, files, times, gt


def read_euroc(d):
    r = os.path.join(d, "mav0") if os.path.isdir(os.path.join(d, "mav0")) else d
    y = open(os.path.join(r, "cam0", "sensor.yaml")).read()

    def lst(key):
        m = re.search(key + r"\s*:\s*\[([^\]]*)\]", y)
        return [float(x) for x in m.group(1).split(",") if x.strip()] if m else []

    fu, fv, cu, cv = lst("intrinsics")
    k = np.array([[fu, 0, cu], [0, fv, cv], [0, 0, 1.0]])
    dist = np.array(lst("distortion_coefficients") or [0, 0, 0, 0])
    names = sorted(f for f in os.listdir(os.path.join(r, "cam0", "data")) if f.endswith(".png"))
    files = [os.path.join(r, "cam0", "data", f) for f in names]
    times = [int(f[:-4]) * 1e-9 for f in names]
    gt = None
    gp = os.path.join(r, "state_groundtruth_estimate0", "data.csv")
    if os.path.exists(gp):
        rows = np.array([[float(x) for x in l.split(",")[:4]] for l in open(gp) if l.strip() and not l.startswith("#")])
        gt = [rows[np.argmin(np.abs(rows[:, 0] * 1e-9 - t)), 1:4] for t in times]
    return k, dist, files, times, gt


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sequence")
    ap.add_argument("--out", required=True, help="trajectory output (TUM)")
    ap.add_argument("--scale", choices=["gt", "none"], default="gt")
    ap.add_argument("--json", help="write timing and counts here")
    a = ap.parse_args()
    d = a.sequence
    if os.path.isdir(os.path.join(d, "image_0")):
        k, dist, files, times, gt = read_kitti(d)
    elif os.path.isdir(os.path.join(d, "mav0", "cam0")) or os.path.isdir(os.path.join(d, "cam0", "data")):
        k, dist, files, times, gt = read_euroc(d)
    else:
        sys.exit(f"{d}: neither a KITTI (image_0/) nor an EuRoC (cam0/data/) sequence")
    if a.scale == "gt" and gt is None:
        sys.exit(f"{d}: --scale gt needs ground truth")

    orb = cv2.ORB_create(nfeatures=1500)
    bf = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True)
    r_wc = np.eye(3)
    t_wc = np.zeros(3)
    poses = [(times[0], r_wc.copy(), t_wc.copy())]
    ms = []
    prev_kp = prev_des = None
    failed = 0
    for i, f in enumerate(files):
        img = cv2.imread(f, cv2.IMREAD_GRAYSCALE)
        if img is None:
            sys.exit(f"cannot read {f}")
        if dist is not None and np.any(dist):
            img = cv2.undistort(img, k, dist)
        t0 = time.perf_counter()
        kp, des = orb.detectAndCompute(img, None)
        if i > 0:
            ok = False
            if des is not None and prev_des is not None:
                matches = sorted(bf.match(prev_des, des), key=lambda m: m.distance)
                matches = matches[: max(8, len(matches) // 3)]
                if len(matches) >= 8:
                    p1 = np.float32([prev_kp[m.queryIdx].pt for m in matches])
                    p2 = np.float32([kp[m.trainIdx].pt for m in matches])
                    try:
                        e, mask = cv2.findEssentialMat(p1, p2, k, method=cv2.RANSAC, prob=0.999, threshold=1.0)
                    except cv2.error:
                        # Degenerate matches (a camera standing still) make OpenCV's solver
                        # assert; the frame counts as failed and the pose is held.
                        e = None
                    if e is not None and e.shape == (3, 3):
                        _, r, t, _ = cv2.recoverPose(e, p1, p2, k, mask=mask)
                        s = np.linalg.norm(gt[i] - gt[i - 1]) if a.scale == "gt" else 1.0
                        # T_w_k = T_w_{k-1} * [R|t]^-1
                        t_wc = t_wc - s * (r_wc @ r.T @ t.ravel())
                        r_wc = r_wc @ r.T
                        ok = True
            failed += 0 if ok else 1
            ms.append((time.perf_counter() - t0) * 1e3)
            poses.append((times[i], r_wc.copy(), t_wc.copy()))
        prev_kp, prev_des = kp, des

    with open(a.out, "w") as out:
        out.write("# timestamp tx ty tz qx qy qz qw\n")
        for t, r, p in poses:
            qw = np.sqrt(max(0.0, 1 + np.trace(r))) / 2
            q = cv2.Rodrigues(r)[0].ravel()
            ang = np.linalg.norm(q)
            axis = q / ang if ang > 0 else np.zeros(3)
            qv = axis * np.sin(ang / 2)
            qw = np.cos(ang / 2)
            out.write(f"{t:.6f} {p[0]:.9f} {p[1]:.9f} {p[2]:.9f} {qv[0]:.9f} {qv[1]:.9f} {qv[2]:.9f} {qw:.9f}\n")
    ms = np.array(ms) if ms else np.zeros(1)
    res = {
        "frames": len(files),
        "failed_frames": failed,
        "scale": a.scale,
        "ms_per_frame_mean": float(ms.mean()),
        "ms_per_frame_p99": float(np.percentile(ms, 99)),
        "fps": float(1e3 / ms.mean()) if ms.mean() > 0 else 0.0,
    }
    print(json.dumps(res))
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=2)


if __name__ == "__main__":
    main()
