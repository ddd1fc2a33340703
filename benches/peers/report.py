"""Writes docs/performance.md from the peers' timings and criterion's estimates (run.sh)."""

import datetime
import json
import os
import platform
import sys
from pathlib import Path

# (criterion id, peer key, peer name, what, target ratio peer/ours or None)
ROWS = [
    ("hpr/2048", "hpr/2048", "Open3D hidden_point_removal", "HPR, 2048 points", 2.0),
    ("hpr/100000", "hpr/100000", "Open3D hidden_point_removal", "HPR, 100k points", 2.0),
    ("fps/512_from_2048", "fps/512_from_2048", "Open3D farthest_point_down_sample", "FPS 512 of 2048", 5.0),
    ("fps/2048_from_100k", "fps/2048_from_100k", "Open3D farthest_point_down_sample", "FPS 2048 of 100k", 5.0),
    ("metrics/chamfer_fscore/2048", "metrics/chamfer_fscore/2048", "point-cloud-utils (2 × k_nearest_neighbors)", "chamfer + F-score, 2048", 2.0),
    ("metrics/chamfer_fscore/100000", "metrics/chamfer_fscore/100000", "point-cloud-utils (2 × k_nearest_neighbors)", "chamfer + F-score, 100k", 2.0),
    ("metrics/chamfer_fscore/2048", "pcu_chamfer_distance/2048", "point-cloud-utils chamfer_distance (CD only)", "chamfer + F-score vs CD only, 2048", None),
    ("metrics/chamfer_fscore/100000", "pcu_chamfer_distance/100000", "point-cloud-utils chamfer_distance (CD only)", "chamfer + F-score vs CD only, 100k", None),
    ("icp/fixed30/2048", "icp/fixed30/2048", "Open3D registration_icp, with_scaling", "scaled ICP, 30 iterations, 2048", 3.0),
    ("icp/fixed30/100000", "icp/fixed30/100000", "Open3D registration_icp, with_scaling", "scaled ICP, 30 iterations, 100k", 3.0),
    ("kdtree/knn16_all/2048", "kdtree/knn16_all/2048", "SciPy cKDTree.query(k=16, workers=-1)", "KNN k=16, all 2048 points", 1.0),
    ("kdtree/knn16_all/100000", "kdtree/knn16_all/100000", "SciPy cKDTree.query(k=16, workers=-1)", "KNN k=16, all 100k points", 1.0),
    ("kdtree/nearest_all/2048", "kdtree/nearest_all/2048", "SciPy cKDTree.query(k=1, workers=-1)", "nearest neighbour, 2048 queries", 1.0),
    ("kdtree/nearest_all/100000", "kdtree/nearest_all/100000", "SciPy cKDTree.query(k=1, workers=-1)", "nearest neighbour, 100k queries", 1.0),
    ("kdtree/build/2048", "kdtree/build/2048", "SciPy cKDTree(points)", "kd-tree build, 2048", None),
    ("kdtree/build/100000", "kdtree/build/100000", "SciPy cKDTree(points)", "kd-tree build, 100k", None),
    ("normals_k16/2048", "normals_k16/2048", "Open3D estimate_normals(KNN 16)", "normals k=16, 2048", None),
    ("normals_k16/100000", "normals_k16/100000", "Open3D estimate_normals(KNN 16)", "normals k=16, 100k", None),
    ("voxel/5mm_100k", "voxel/5mm_100k", "Open3D voxel_down_sample", "voxel 5 mm, 100k", None),
]
# Ours only (no peer does the same thing).
OURS = [
    ("viewpoint/2048_64dirs", "viewpoint search, 2048 points, 64 directions (64 HPRs)"),
    ("render_cloud_2px/2048", "cloud depth splats, 2048 points, 400×300"),
    ("render_cloud_2px/100000", "cloud depth splats, 100k points, 400×300"),
    ("render_mesh/pybullet_mug_400x300", "mesh depth ray casting, 400×300"),
    ("icp/multi_start/2048", "ICP with 25 multi-starts (default parameters), 2048"),
    ("metrics/dcd/2048", "density-aware CD, 2048"),
    ("metrics/all_unit_sphere/2048", "all completion metrics, unit-sphere, 2048"),
    ("metrics/all_unit_sphere/100000", "all completion metrics, unit-sphere, 100k"),
    ("hpr/parry3d_hull_100000", "parry3d convex hull of the same 100k flipped points (the alternative HPR hull)"),
]


def criterion_seconds(root, bench_id):
    path = Path(root, *bench_id.split("/"), "new", "estimates.json")
    if not path.exists():
        return None
    est = json.loads(path.read_text())
    return est["median"]["point_estimate"] * 1e-9


def ms(s):
    return "–" if s is None else (f"{s * 1e3:.3f}" if s < 0.1 else f"{s * 1e3:.1f}")


def main():
    peers = json.loads(Path(sys.argv[1]).read_text())
    root = sys.argv[2]
    lines = [
        "# Performance",
        "",
        "Measured by `bash benches/peers/run.sh`, which runs the criterion benches",
        "(`benches/sampling_hpr_depth.rs`, `benches/icp_metrics.rs`) and times the peers on the",
        "same input files in the same session, then writes this page. Times are medians",
        "(criterion's median estimate; the peers: median of 10 calls after a warm-up, 3 for",
        "100k ICP/metrics). Ratio = peer time / our time (higher is better for us).",
        "",
        f"Machine: {os.cpu_count()} cores, {platform.processor() or platform.machine()}, "
        f"{platform.platform()}; measured {datetime.date.today().isoformat()}.",
        f"Peers: " + ", ".join(f"{k} {v}" for k, v in sorted(peers["versions"].items())) + ".",
        "",
        "| operation | ours (ms) | peer | peer (ms) | ratio | target | met |",
        "| --- | ---: | --- | ---: | ---: | ---: | :---: |",
    ]
    for ours_id, peer_id, peer_name, what, target in ROWS:
        ours = criterion_seconds(root, ours_id)
        peer = peers["seconds"].get(peer_id)
        ratio = peer / ours if ours and peer else None
        met = "" if target is None or ratio is None else ("yes" if ratio >= target else "**no**")
        lines.append(
            f"| {what} | {ms(ours)} | {peer_name} | {ms(peer)} | "
            f"{'–' if ratio is None else f'{ratio:.2f}×'} | {'–' if target is None else f'≥ {target:g}×'} | {met} |"
        )
    lines += ["", "Ours only:", "", "| operation | ours (ms) |", "| --- | ---: |"]
    for ours_id, what in OURS:
        lines.append(f"| {what} | {ms(criterion_seconds(root, ours_id))} |")
    notes = Path(__file__).with_name("NOTES.md")
    if notes.exists():
        lines += ["", notes.read_text().strip()]
    print("\n".join(lines))


if __name__ == "__main__":
    main()
