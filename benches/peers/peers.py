"""Times the peers (Open3D, point-cloud-utils, SciPy) on the same inputs as the criterion benches.

Run through `benches/peers/run.sh`, which builds the inputs with `tosc sample` (same meshes,
point counts and seeds as the Rust benches), runs this script and the criterion benches in
the same session, and writes docs/performance.md. Prints one JSON object: op -> seconds
(median of repeats, after one warm-up).
"""

import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import open3d as o3d
import point_cloud_utils as pcu
from scipy.spatial import cKDTree


def median_time(fn, repeats):
    fn()  # warm-up (allocations, lazy init)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def cloud(points):
    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(points.astype(np.float64))
    return pcd


def main():
    inputs = Path(sys.argv[1])
    spec = json.loads((inputs / "spec.json").read_text())
    out = {}
    for case in spec["cases"]:
        op, n = case["op"], case["n"]
        a = np.load(inputs / case["a"]).astype(np.float64)
        b = np.load(inputs / case["b"]).astype(np.float64) if "b" in case else None
        reps = case.get("repeats", 10)
        key = f"{op}/{n}"
        if op == "hpr":
            pcd = cloud(a)
            cam = case["camera"]
            radius = case["radius"]
            out[key] = median_time(lambda: pcd.hidden_point_removal(cam, radius), reps)
        elif op == "fps":
            pcd = cloud(a)
            k = case["k"]
            out[key] = median_time(lambda: pcd.farthest_point_down_sample(k), reps)
        elif op == "voxel":
            pcd = cloud(a)
            out[key] = median_time(lambda: pcd.voxel_down_sample(case["voxel"]), reps)
        elif op == "normals":
            pcd = cloud(a)
            param = o3d.geometry.KDTreeSearchParamKNN(knn=case["k"])
            out[key] = median_time(lambda: pcd.estimate_normals(param), reps)
        elif op == "chamfer_fscore":
            af, bf = a.astype(np.float32), b.astype(np.float32)
            tau = case["threshold"]

            def cd_f():
                # The cheapest complete route with point-cloud-utils: one KNN pass each way,
                # then chamfer and F-score from the same distances.
                dab, _ = pcu.k_nearest_neighbors(af, bf, 1)
                dba, _ = pcu.k_nearest_neighbors(bf, af, 1)
                cd = 0.5 * (dab.mean() + dba.mean())
                p, r = (dab < tau).mean(), (dba < tau).mean()
                return cd, (2 * p * r / (p + r) if p + r > 0 else 0.0)

            out[key] = median_time(cd_f, reps)
            out[f"pcu_chamfer_distance/{n}"] = median_time(lambda: pcu.chamfer_distance(af, bf), reps)
        elif op == "icp":
            src, tgt = cloud(a), cloud(b)
            est = o3d.pipelines.registration.TransformationEstimationPointToPoint(with_scaling=True)
            crit = o3d.pipelines.registration.ICPConvergenceCriteria(
                relative_fitness=0.0, relative_rmse=0.0, max_iteration=case["iterations"]
            )
            init = np.eye(4)
            max_dist = case["max_correspondence_distance"]
            out[key] = median_time(
                lambda: o3d.pipelines.registration.registration_icp(src, tgt, max_dist, init, est, crit),
                reps,
            )
        elif op == "knn":
            k = case["k"]
            out[key] = median_time(lambda: cKDTree(a).query(a, k=k, workers=-1), reps)
        else:
            raise SystemExit(f"unknown op {op}")
        print(f"{key}: {out[key] * 1e3:.3f} ms", file=sys.stderr)
    versions = {
        "open3d": o3d.__version__,
        "point_cloud_utils": getattr(pcu, "__version__", "?"),
        "numpy": np.__version__,
        "scipy": __import__("scipy").__version__,
    }
    print(json.dumps({"seconds": out, "versions": versions}))


if __name__ == "__main__":
    main()
