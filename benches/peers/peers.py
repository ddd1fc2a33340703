"""Times the peers (Open3D, point-cloud-utils, SciPy) on the inputs the criterion benches use.

Run by `benches/peers/run.sh`, which first runs the criterion benches (they write
`out/bench-inputs/manifest.json` and the `.npy` clouds) and `tosc sample` (the ICP and
metric inputs: the same `sample_mesh(mesh, n, seed)` calls as `benches/icp_metrics.rs`).
Prints one JSON object: {"seconds": {case: median seconds}, "versions": {...}}.
Every case: one warm-up call, then the median of `REPEATS` timed calls.
"""

import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import open3d as o3d
import point_cloud_utils as pcu
import scipy
from scipy.spatial import cKDTree

REPEATS = 10


def median_time(fn, repeats=REPEATS):
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def o3d_cloud(points):
    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(points.astype(np.float64))
    return pcd


def bench_transform(points):
    """benches/icp_metrics.rs `bench_transform`: 1.05 · R(5° about (1,2,3)) · p + (0.005, −0.003, 0.004)."""
    axis = np.array([1.0, 2.0, 3.0])
    axis /= np.linalg.norm(axis)
    angle = np.deg2rad(5.0)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    r = np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * (k @ k)
    return 1.05 * points @ r.T + np.array([0.005, -0.003, 0.004])


def main():
    inputs = Path(sys.argv[1])
    manifest = json.loads((inputs / "manifest.json").read_text())
    clouds = {c["name"]: c for c in manifest["clouds"]}
    load = lambda name: np.load(inputs / clouds[name]["file"]).astype(np.float64)
    out = {}

    def record(key, seconds):
        out[key] = seconds
        print(f"{key}: {seconds * 1e3:.3f} ms", file=sys.stderr)

    # Sampling, normals, HPR: the kernels bench's own inputs.
    small, large = sorted(clouds, key=lambda n: clouds[n]["points"])
    for name, n in [(small, 512)]:
        pcd = o3d_cloud(load(name))
        record("fps/512_from_2048", median_time(lambda: pcd.farthest_point_down_sample(n)))
    pcd_large = o3d_cloud(load(large))
    record("fps/2048_from_100k", median_time(lambda: pcd_large.farthest_point_down_sample(2048), 5))
    record("voxel/5mm_100k", median_time(lambda: pcd_large.voxel_down_sample(manifest["voxel_size"])))
    for name in (small, large):
        pcd = o3d_cloud(load(name))
        param = o3d.geometry.KDTreeSearchParamKNN(knn=manifest["normals_k"])
        record(f"normals_k16/{clouds[name]['points']}", median_time(lambda: pcd.estimate_normals(param)))
    for name in (small, large):
        pcd = o3d_cloud(load(name))
        cam, radius = clouds[name]["hpr_camera"], clouds[name]["hpr_radius"]
        record(f"hpr/{clouds[name]['points']}", median_time(lambda: pcd.hidden_point_removal(cam, radius)))

    # ICP, metrics, kd-tree: samples of the mug made by `tosc sample` (run.sh).
    for n in (2048, 100000):
        src = np.load(inputs / f"mug_{n}_s1.npy").astype(np.float64)
        tgt = bench_transform(np.load(inputs / f"mug_{n}_s2.npy").astype(np.float64))
        s, t = o3d_cloud(src), o3d_cloud(tgt)
        est = o3d.pipelines.registration.TransformationEstimationPointToPoint(with_scaling=True)
        crit = o3d.pipelines.registration.ICPConvergenceCriteria(
            relative_fitness=0.0, relative_rmse=0.0, max_iteration=30
        )
        reps = REPEATS if n < 10000 else 3
        record(
            f"icp/fixed30/{n}",
            median_time(
                lambda: o3d.pipelines.registration.registration_icp(s, t, 1.0, np.eye(4), est, crit), reps
            ),
        )

        a = np.load(inputs / f"mug_{n}_s3.npy").astype(np.float32)
        b = np.load(inputs / f"mug_{n}_s4.npy").astype(np.float32)
        tau = 0.001

        def cd_f():
            # The cheapest complete route with point-cloud-utils: one nearest-neighbour pass
            # each way, then CD-ℓ1, CD-ℓ2 and the F-Score from the same distances.
            dab, _ = pcu.k_nearest_neighbors(a, b, 1)
            dba, _ = pcu.k_nearest_neighbors(b, a, 1)
            p, r = (dab < tau).mean(), (dba < tau).mean()
            return 0.5 * (dab.mean() + dba.mean()), (dab**2).mean() + (dba**2).mean(), 2 * p * r / max(p + r, 1e-12)

        record(f"metrics/chamfer_fscore/{n}", median_time(cd_f, reps))
        record(f"pcu_chamfer_distance/{n}", median_time(lambda: pcu.chamfer_distance(a, b), reps))

        a64 = a.astype(np.float64)
        record(f"kdtree/build/{n}", median_time(lambda: cKDTree(a64)))
        tree = cKDTree(a64)
        record(f"kdtree/knn16_all/{n}", median_time(lambda: tree.query(a64, k=16, workers=-1), reps))
        b64 = b.astype(np.float64)
        record(f"kdtree/nearest_all/{n}", median_time(lambda: tree.query(b64, k=1, workers=-1), reps))

    versions = {
        "open3d": o3d.__version__,
        "point_cloud_utils": getattr(pcu, "__version__", "0.34.0"),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
    }
    print(json.dumps({"seconds": out, "versions": versions}))


if __name__ == "__main__":
    main()
