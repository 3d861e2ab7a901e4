"""Benchmark: uwcore.icp_point_to_plane / shape_metrics against Open3D, the library a user would
otherwise pick to measure "RMSE to the ground-truth shape after ICP".

Data: a bumpy, curved 0.2 m x 0.2 m height field at z ~ 0.6 m as a 101x101-vertex mesh (20 000
triangles); N points (default 100 000) sampled on it with 0.5 mm Gaussian noise per axis and
moved off by a known rigid offset (1.5 deg about the patch centre + (3, -2, 4) mm).

- uwcore: one call, exact point-to-triangle distances on the mesh (BVH), trimmed (5 %) point-to-
  plane ICP, RMSE of the inliers' true distances.
- Open3D (the usual workflow, as its tutorials do it): sample the mesh into a target cloud with
  triangle normals (`sample_points_uniformly`, 200 000 points, done once and not timed),
  `registration_icp` point-to-plane with the same 0.02 m correspondence distance and 50
  iterations, then the true distances to the mesh at the found pose with
  `RaycastingScene.compute_distance` (Embree, float32) and the same 5 % trimming for the RMSE.

Both run in this process, interleaved, on all cores (Open3D: OpenMP; uwcore: its rayon pool).
Reports median times, their ratio, pose errors against the truth, both RMSEs, and Open3D's
distance RMSE at uwcore's pose (an independent check of our exact distances).

Usage (after `maturin develop --release` in the venv and
`pip install -r python/requirements-bench.txt`; Open3D needs the system library libusb-1.0-0):

    .venv/bin/python benches/icp_vs_open3d.py [--points 100000] [--reps 5] [--json]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import open3d as o3d

import uwcore


def bumpy_mesh(n: int = 101) -> tuple[np.ndarray, np.ndarray]:
    x, y = np.meshgrid(np.linspace(-0.1, 0.1, n), np.linspace(-0.1, 0.1, n))
    z = 0.6 + 0.01 * np.sin(40 * x) * np.cos(30 * y) + 0.5 * (x**2 + 2 * y**2)
    pos = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    v = (np.arange(n - 1)[None, :] + n * np.arange(n - 1)[:, None]).ravel()
    tris = np.concatenate(
        [np.stack([v, v + 1, v + n + 1], 1), np.stack([v, v + n + 1, v + n], 1)]
    ).astype(np.uint32)
    return pos, tris


def rigid(angle_deg: float, axis, shift, centre) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    a = np.radians(angle_deg)
    r = np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = centre + np.asarray(shift) - r @ centre
    return m


def sample(pos, tris, count, sigma, seed) -> np.ndarray:
    rng = np.random.default_rng(seed)
    out = []
    while sum(len(o) for o in out) < count:
        t = pos[tris[rng.integers(0, len(tris), count)]]
        u, v = rng.random(count), rng.random(count)
        flip = u + v > 1
        u[flip], v[flip] = 1 - u[flip], 1 - v[flip]
        p = t[:, 0] + (t[:, 1] - t[:, 0]) * u[:, None] + (t[:, 2] - t[:, 0]) * v[:, None]
        p += rng.normal(0, sigma, p.shape)
        out.append(p[(np.abs(p[:, 0]) < 0.085) & (np.abs(p[:, 1]) < 0.085)])
    return np.concatenate(out)[:count]


def transform(m: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ m[:3, :3].T + m[:3, 3]


def pose_error(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    d = np.linalg.inv(a) @ b
    ang = np.arccos(np.clip((np.trace(d[:3, :3]) - 1) / 2, -1, 1))
    return float(np.linalg.norm(d[:3, 3])), float(ang)


def trimmed_rmse(d: np.ndarray, max_d: float, trim: float) -> float:
    d = np.sort(d[d <= max_d])
    keep = int(np.ceil((1 - trim) * len(d)))
    return float(np.sqrt(np.mean(d[:keep] ** 2)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()

    pos, tris = bumpy_mesh()
    truth = rigid(1.5, [0.3, -0.5, 0.8], [0.003, -0.002, 0.004], np.array([0, 0, 0.61]))
    src = transform(np.linalg.inv(truth), sample(pos, tris, a.points, 0.0005, 1))
    max_d, trim = 0.02, 0.05

    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(pos), o3d.utility.Vector3iVector(tris.astype(np.int32))
    )
    mesh.compute_triangle_normals()
    target = mesh.sample_points_uniformly(number_of_points=200_000, use_triangle_normal=True)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    src_pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
    est = o3d.pipelines.registration.TransformationEstimationPointToPlane()
    crit = o3d.pipelines.registration.ICPConvergenceCriteria(
        relative_fitness=1e-9, relative_rmse=1e-9, max_iteration=50
    )

    def run_uw():
        return uwcore.icp_point_to_plane(
            src, pos, tris, max_correspondence_m=max_d, trim_fraction=trim
        )

    def run_o3d():
        reg = o3d.pipelines.registration.registration_icp(
            src_pc, target, max_d, np.eye(4), est, crit
        )
        d = scene.compute_distance(
            o3d.core.Tensor(transform(reg.transformation, src).astype(np.float32))
        ).numpy()
        return reg, trimmed_rmse(d.astype(np.float64), max_d, trim)

    t_uw, t_o3d = [], []
    for _ in range(a.reps):
        t0 = time.perf_counter()
        r_uw = run_uw()
        t_uw.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        r_o3d, rmse_o3d = run_o3d()
        t_o3d.append(time.perf_counter() - t0)

    d_at_uw = scene.compute_distance(
        o3d.core.Tensor(transform(r_uw.target_from_source, src).astype(np.float32))
    ).numpy()
    uw_dt, uw_da = pose_error(r_uw.target_from_source, truth)
    o3_dt, o3_da = pose_error(np.asarray(r_o3d.transformation), truth)
    out = {
        "points": len(src),
        "triangles": len(tris),
        "uwcore_median_s": statistics.median(t_uw),
        "open3d_median_s": statistics.median(t_o3d),
        "open3d_over_uwcore": statistics.median(t_o3d) / statistics.median(t_uw),
        "uwcore_iterations": r_uw.iterations,
        "uwcore_rmse_mm": 1e3 * r_uw.rmse_m,
        "uwcore_rmse_before_mm": 1e3 * r_uw.rmse_before_m,
        "open3d_rmse_mm": 1e3 * rmse_o3d,
        "open3d_distance_rmse_at_uwcore_pose_mm": 1e3
        * trimmed_rmse(d_at_uw.astype(np.float64), max_d, trim),
        "uwcore_pose_error_mm_deg": [1e3 * uw_dt, np.degrees(uw_da)],
        "open3d_pose_error_mm_deg": [1e3 * o3_dt, np.degrees(o3_da)],
    }
    if a.json:
        print(json.dumps(out, indent=2))
    else:
        for k, v in out.items():
            print(f"{k:40s} {v}")


if __name__ == "__main__":
    main()
