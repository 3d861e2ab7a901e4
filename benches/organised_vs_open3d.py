"""Benchmark: the pipeline's outliers and normals stages (uw_core::cloud, k-d tree and organised)
against Open3D, the library a user would otherwise pick, on the same ~300k-point cloud.

Data: a simulator seabed filling a 640x480 view at 0.6 m, matched by SGM through the pipeline with
outlier removal off (the example `crates/uw-pipeline/examples/organised_vs_kdtree.rs` renders,
matches, times both uw paths and writes the points). Then, in this process, Open3D on exactly
those points with the same neighbourhood size k:

- `PointCloud.remove_statistical_outlier(nb_neighbors=k, std_ratio=2.0)` (the uw rule: mean
  distance to the k nearest, kept when <= mean + 2 std);
- `PointCloud.estimate_normals(KDTreeSearchParamKNN(k))` then
  `orient_normals_towards_camera_location([0, 0, 0])` (uw orients toward the camera too);
- `io.write_point_cloud(..., write_ascii=False)` of those points with their normals (binary PLY),
  against uw's `write_ply_cloud` of the same points with its normals.

The example also times the pipeline's write stage (every output file) and reports the goal-4
figure: outliers + normals + mesh + write over the match time.

uw: k nearest by k-d tree, or the 5x5 image window (k = 16 -> r = 2, 24 neighbours) of the
organised path; the organised normals also with the pipeline's default 9x9 window (r = 4). The
example also runs the whole pipeline on the SGM cloud both ways and reports its stage times. All on every core (Open3D: OpenMP; uw: its rayon pool). Reports median times and
the ratios Open3D / uw.

Usage (release build; needs `pip install numpy open3d==0.20.0`, Open3D needs libusb-1.0-0):

    nice -n 10 .venv/bin/python benches/organised_vs_open3d.py [--reps 5] [--k 16] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import tempfile
import time

import numpy as np
import open3d as o3d

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def timed(reps: int, f):
    times, out = [], None
    for _ in range(reps):
        t = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t)
    return statistics.median(times), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--k", type=int, default=16)
    ap.add_argument("--json", action="store_true", help="print only the JSON result")
    a = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        pts_path = os.path.join(tmp, "points.f64")
        cmd = [
            "cargo",
            "run",
            "--quiet",
            "--release",
            "-p",
            "uw-pipeline",
            "--example",
            "organised_vs_kdtree",
            "--",
            "--reps",
            str(a.reps),
            "--k",
            str(a.k),
            "--points",
            pts_path,
        ]
        uw = json.loads(
            subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True, text=True).stdout
        )
        pts = np.fromfile(pts_path, dtype="<f8").reshape(-1, 3)
    assert len(pts) == uw["points"], (len(pts), uw["points"])

    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
    o3d_sor_s, (_, kept) = timed(
        a.reps, lambda: pcd.remove_statistical_outlier(nb_neighbors=a.k, std_ratio=uw["std_ratio"])
    )

    def normals():
        c = o3d.geometry.PointCloud(pcd)
        c.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(a.k))
        c.orient_normals_towards_camera_location(np.zeros(3))
        return c

    o3d_n_s, with_normals = timed(a.reps, normals)
    with tempfile.TemporaryDirectory() as tmp:
        ply = os.path.join(tmp, "cloud.ply")
        o3d_write_s, _ = timed(
            a.reps, lambda: o3d.io.write_point_cloud(ply, with_normals, write_ascii=False)
        )
    res = dict(uw)
    res.update(
        open3d_version=o3d.__version__,
        open3d_outliers_s=o3d_sor_s,
        open3d_normals_s=o3d_n_s,
        open3d_kept=len(kept),
        open3d_over_organised_outliers=o3d_sor_s / uw["organised_outliers_s"],
        open3d_over_kdtree_outliers=o3d_sor_s / uw["kdtree_outliers_s"],
        open3d_over_organised_normals=o3d_n_s / uw["organised_normals_s"],
        open3d_over_kdtree_normals=o3d_n_s / uw["kdtree_normals_s"],
        kdtree_over_organised_outliers=uw["kdtree_outliers_s"] / uw["organised_outliers_s"],
        kdtree_over_organised_normals=uw["kdtree_normals_s"] / uw["organised_normals_s"],
        open3d_over_organised_normals_pipeline_radius=o3d_n_s
        / uw["organised_normals_pipeline_radius_s"],
        open3d_ply_write_s=o3d_write_s,
        open3d_over_uw_ply_write=o3d_write_s / uw["ply_cloud_with_normals_write_s"],
        # Goal 4 against Open3D: outliers + normals (pipeline window) + cloud PLY, same points.
        open3d_outliers_normals_write_s=o3d_sor_s + o3d_n_s + o3d_write_s,
        uw_outliers_normals_write_s=uw["organised_outliers_s"]
        + uw["organised_normals_pipeline_radius_s"]
        + uw["ply_cloud_with_normals_write_s"],
    )
    res["open3d_over_uw_outliers_normals_write"] = (
        res["open3d_outliers_normals_write_s"] / res["uw_outliers_normals_write_s"]
    )
    if a.json:
        print(json.dumps(res, indent=2))
        return
    print(
        f"{res['points']} points ({res['grid'][0]}x{res['grid'][1]} grid), k = {a.k} (window r = {res['window_radius_px']}), "
        f"{res['threads']} threads, median of {a.reps}; match stage {res['match_s']:.3f} s"
    )
    print(f"{'':12}{'k-d tree':>10}{'organised':>11}{'Open3D':>9}{'O3D/org':>9}{'kd/org':>8}")
    for stage in ("outliers", "normals"):
        kd, org, o3 = (
            res[f"kdtree_{stage}_s"],
            res[f"organised_{stage}_s"],
            res[f"open3d_{stage}_s"],
        )
        print(f"{stage:12}{kd:10.3f}{org:11.3f}{o3:9.3f}{o3 / org:9.2f}{kd / org:8.2f}")
    kd, org, o3 = (
        res["kdtree_normals_s"],
        res["organised_normals_pipeline_radius_s"],
        res["open3d_normals_s"],
    )
    print(
        f"{'normals r=' + str(res['pipeline_normals_radius_px']):12}{kd:10.3f}{org:11.3f}{o3:9.3f}{o3 / org:9.2f}{kd / org:8.2f}"
        "  (the pipeline's default window)"
    )
    print(
        f"kept: k-d tree {res['kdtree_kept']}, organised {res['organised_kept']}, both {res['kept_by_both']}, Open3D {res['open3d_kept']}"
    )
    for name in ("kdtree", "organised"):
        p = res[f"pipeline_{name}"]
        st = ", ".join(f"{s} {t:.3f}" for s, t in p["stage_seconds"])
        print(f"pipeline ({name}, SGM cloud, {p['points']} points kept): {st}")
    print(
        f"binary PLY of the cloud with normals: uw {res['ply_cloud_with_normals_write_s']:.3f} s, "
        f"Open3D {res['open3d_ply_write_s']:.3f} s (O3D/uw {res['open3d_over_uw_ply_write']:.2f})"
    )
    print(
        f"outliers + normals (r={res['pipeline_normals_radius_px']}) + PLY: uw {res['uw_outliers_normals_write_s']:.3f} s, "
        f"Open3D {res['open3d_outliers_normals_write_s']:.3f} s (O3D/uw {res['open3d_over_uw_outliers_normals_write']:.2f})"
    )
    p = res["pipeline_organised"]
    print(
        f"goal 4 (pipeline, SGM cloud, {p['points']} points, {p['triangles']} triangles): outliers + normals + mesh + write "
        f"{p['outliers_normals_mesh_write_s']:.3f} s = {p['post_over_match']:.2f}x the match stage (write {p['write_s']:.3f} s)"
    )
    print(
        f"organised normals within 5/10/20 deg of the k-d tree ones: "
        f"{res['normals_within_5deg']:.3f} / {res['normals_within_10deg']:.3f} / {res['normals_within_20deg']:.3f}"
    )


if __name__ == "__main__":
    main()
