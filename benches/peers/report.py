"""Writes docs/performance.md, every section of it, from one run of benches/peers/run.sh.

    python report.py RUN_DIR CRITERION_DIR > docs/performance.md

RUN_DIR holds what run.sh measured besides criterion: peers.json (peers.py), machine.json,
startup.json (the app's start-up), huge.md (scripts/huge_clouds.sh) and batch.md
(scripts/batch_throughput.sh). CRITERION_DIR is criterion's output folder; every bench is
found by the `full_id` criterion records beside its estimates. Nothing on the page is
written by hand: each figure comes from this run, each verdict from comparing it with its
target here, and a missing measurement shows as "–" with "not measured".
"""

import json
import re
import statistics
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent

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
    ("icp/single_view/2048", "ICP onto one scanner view (default parameters), 2048"),
    ("icp/warm_start/2048", "ICP warm start, refinement alone (the app's re-run), 2048"),
    ("metrics/dcd/2048", "density-aware CD, 2048"),
    ("metrics/all_unit_sphere/2048", "all completion metrics, unit-sphere, 2048"),
    ("hpr/parry3d_hull_100000", "parry3d convex hull of the same 100k flipped points (the alternative HPR hull)"),
]

# Sections of criterion benches: (title, command, what it measures, rows). A row is
# (criterion id, what, target in seconds or None).
SECTIONS = [
    (
        "Completion pipeline: the interactive re-run (`benches/pipeline.rs`)",
        "cargo bench --bench pipeline",
        "After a change of `w_task`, the stages it invalidates re-run for 5 candidates of 2048 "
        "points (a scan of `pybullet_mug.obj`, the prior generator, λ = 0.1 … 0.9); the global "
        "ICP search comes from the cache, so align is the Eq. 1 refinement of each candidate. "
        "The DAE is `assets/models/dae.onnx`; tract is the default backend, with one session "
        "per core, and the `ort` row is ONNX Runtime (`TOSC_ONNXRUNTIME_LIB`).",
        [
            ("rerun/align_fuse_after_w_task", "stages 5–6 (align, fuse)", None),
            ("rerun/align_fuse_score_restore_tract_1_session", "stages 5–8, tract, one session (the clouds in turn)", None),
            ("rerun/align_fuse_score_restore_tract", "**stages 5–8, tract, one session per core (the default)**", 0.1),
            ("rerun/align_fuse_score_restore_ort", "stages 5–8, ONNX Runtime", 0.1),
        ],
    ),
    (
        "The DAE (`benches/dae.rs`)",
        "cargo bench --bench dae",
        "The shipped DAE on 5 held-out DAE samples of 2048 points: `score` runs the encoder "
        "alone (stage 7), `score_restore` the whole graph (stage 8 runs it on one cloud).",
        [
            ("dae/patchify_2048_64x32", "patchify (FPS 64 centres, 32 neighbours each)", None),
            ("dae/tract/score_5", "tract, score 5 clouds (stage 7)", None),
            ("dae/tract/score_restore_1", "tract, score and restore 1 cloud (stage 8)", None),
            ("dae/tract/score_restore_5", "tract, score and restore 5 clouds", None),
            ("dae/onnxruntime/score_5", "ONNX Runtime, score 5 clouds", None),
            ("dae/onnxruntime/score_restore_1", "ONNX Runtime, score and restore 1 cloud", None),
            ("dae/onnxruntime/score_restore_5", "ONNX Runtime, score and restore 5 clouds", None),
        ],
    ),
    (
        "FlowGrasp: sampling and refinement (`benches/flowgrasp.rs`)",
        "cargo bench --bench flowgrasp",
        "tract, the bundled partial mug, the shipped model (`assets/models/flowgrasp_*.onnx`). "
        "The refinement runs against the bundled complete mug as oriented points (what stage 9 "
        "refines against without a mesh), its signed-distance grids built anew each time.",
        [
            ("flowgrasp/encode_2048", "encode (resample, patchify, encoder)", None),
            ("flowgrasp/sample_20x10_euler", "sample 20 grasps, 10 Euler steps", 0.05),
            ("flowgrasp/sample_20x10_midpoint", "sample 20 grasps, 10 midpoint steps", None),
            ("flowgrasp/sample_20x10_rk4", "sample 20 grasps, 10 RK4 steps", None),
            ("flowgrasp/refine_20x40", "refine 20 grasps, 40 iterations", None),
            ("flowgrasp/sample_and_refine_20", "sample (Euler) and refine 20 grasps", None),
            ("flowgrasp/encode_2048+flowgrasp/sample_and_refine_20", "**20 grasps from a cloud: encode, sample, refine**", 1.0),
        ],
    ),
    (
        "Grasp metrics and physics (`benches/grasp_metrics.rs`)",
        "cargo bench --bench grasp_metrics",
        "Shadow hand (2048 surface samples, 21 convex pieces) around `robosuite_bottle.stl`, "
        "8 grasps cycled; times per grasp except `vhacd` (once per object).",
        [
            ("grasp/contact_depth", "pose + per-point contacts + depth", None),
            ("grasp/evaluate_5mm", "+ penetration volume on a 5 mm lattice", 0.02),
            ("grasp/evaluate_2mm", "penetration volume on a 2 mm lattice", None),
            ("grasp/displacement", "displacement (35 steps, rapier3d, world built per grasp)", None),
            ("grasp/six_direction", "six-direction test (6 × 50 steps)", None),
            ("grasp/vhacd", "convex decomposition of the object (V-HACD)", None),
        ],
    ),
    (
        "The grasp synthesiser (`benches/synth.rs`)",
        "cargo bench --bench synth",
        "The energy-based synthesiser that makes FlowGrasp's training grasps.",
        [
            ("synth/bottle_1_start_default", "a bottle, 1 start", None),
            ("synth/bottle_8_starts_default", "a bottle, 8 starts", None),
            ("synth/mug_dataset_object", "a mug, as the data set makes it (every start)", None),
        ],
    ),
    (
        "Offscreen rendering (`benches/render.rs`)",
        "WGPU_BACKEND=vulkan cargo bench --bench render",
        "800×600, 2 px splats, eye-dome lighting on. A frame is everything a screenshot costs "
        "once the cloud is on the GPU: uniforms, the scene pass, the composite, the copy back and "
        "the map. `render_points` runs on the adapter `tosc render` opens (`WGPU_BACKEND=vulkan`: "
        "lavapipe without a GPU); `render_lod` on the one the app takes (llvmpipe through GL "
        "without a GPU), a moving frame drawing at most 500k points as the app's views do while "
        "the camera moves, a resting frame every point. An offscreen frame here includes the "
        "read-back of its pixels, which the app's window does not pay: the app's orbit rate "
        "(issue 15's bar of 10 frames per second at 10M points) shows in its status bar and "
        "is not measured by this script.",
        [
            ("render_points_800x600/upload/100000", "upload, 100k points", None),
            ("render_points_800x600/frame/100000", "frame, 100k points", None),
            ("render_points_800x600/upload/1000000", "upload, 1M points", None),
            ("render_points_800x600/frame/1000000", "frame, 1M points", 1.0),
            ("render_points_800x600/upload/5000000", "upload, 5M points", None),
            ("render_points_800x600/frame/5000000", "frame, 5M points", None),
            ("render_lod_800x600/moving/1000000", "level of detail, 1M points, moving", None),
            ("render_lod_800x600/resting/1000000", "level of detail, 1M points, resting", None),
            ("render_lod_800x600/moving/10000000", "level of detail, 10M points, moving", None),
            ("render_lod_800x600/resting/10000000", "level of detail, 10M points, resting", None),
        ],
    ),
]


class Times(dict):
    """full_id → median seconds; `a+b` is the sum of both (missing if either is)."""

    def get(self, key, default=None):
        parts = [super(Times, self).get(k) for k in key.split("+")]
        return default if any(p is None for p in parts) else sum(parts)


def load_criterion(root):
    """full_id → median seconds, for every bench criterion has results of."""
    out = Times()
    for bench in Path(root).rglob("new/benchmark.json"):
        est = bench.with_name("estimates.json")
        if not est.exists():
            continue
        full_id = json.loads(bench.read_text())["full_id"]
        out[full_id] = json.loads(est.read_text())["median"]["point_estimate"] * 1e-9
    return out


def ms(s):
    if s is None:
        return "–"
    if s < 0.1:
        return f"{s * 1e3:.3f}"
    return f"{s * 1e3:,.1f}"


def duration(s):
    if s is None:
        return "–"
    return f"{s * 1e3:.1f} ms" if s < 1 else f"{s:.2f} s"


def verdict(ok):
    if ok is None:
        return "not measured"
    return "yes" if ok else "**no**"


def pins():
    """Package → pinned version, from requirements.txt."""
    out = {}
    for line in (HERE / "requirements.txt").read_text().splitlines():
        m = re.match(r"^([A-Za-z0-9_.-]+)==([^\s#]+)", line.strip())
        if m:
            out[m.group(1).lower().replace("_", "-")] = m.group(2)
    return out


def main():
    run = Path(sys.argv[1])
    crit = load_criterion(sys.argv[2])

    def read(name):
        p = run / name
        return p.read_text() if p.exists() else None

    peers = json.loads(read("peers.json") or '{"seconds": {}, "versions": {}}')
    machine = json.loads(read("machine.json") or "{}")
    startup = json.loads(read("startup.json") or "null")
    targets = []  # (what, measured, target, met)

    lines = [
        "# Performance",
        "",
        "Written whole by `bash benches/peers/run.sh`, from one run: the criterion benches "
        "(`benches/*.rs`, criterion's optimised bench profile), the peers timed on the same "
        "input files in the same session, the app's start-up, `scripts/batch_throughput.sh` "
        "and `scripts/huge_clouds.sh` (release build). Criterion times are its median "
        "estimate; the peers' the median of 10 calls after a warm-up (3 for 100k ICP and "
        "metrics). Nothing here is written by hand: re-running the script replaces every "
        "figure and every verdict.",
        "",
        f"Run: {machine.get('date', '–')}; {machine.get('cores', '–')} cores "
        f"({machine.get('cpu', '–')}), {machine.get('memory_gib', '–')} GiB, "
        f"{machine.get('os', '–')}; {machine.get('tosc', '–')}; "
        f"load average {machine.get('load_before', '–')} before the run.",
    ]
    pinned = pins()
    versions = []
    for name, v in sorted(peers.get("versions", {}).items()):
        pin = pinned.get(name.lower().replace("_", "-"))
        mark = "" if pin == v else (f" (**pinned {pin}**)" if pin else " (not pinned)")
        versions.append(f"{name} {v}{mark}")
    lines += [
        f"Peers: {', '.join(versions) or 'not run'}; "
        + (
            "every version is its pin in `benches/peers/requirements.txt`."
            if versions and all(" (" not in v for v in versions)
            else "versions differing from the pins in `benches/peers/requirements.txt` are marked."
        ),
        "",
        "TARGETS_PLACEHOLDER",
        "",
        "## Kernels against their peers (`benches/sampling_hpr_depth.rs`, `benches/icp_metrics.rs`)",
        "",
        "Ratio = peer time / our time (higher is better for us).",
        "",
        "| operation | ours (ms) | peer | peer (ms) | ratio | target | met |",
        "| --- | ---: | --- | ---: | ---: | ---: | :---: |",
    ]
    for ours_id, peer_id, peer_name, what, target in ROWS:
        ours = crit.get(ours_id)
        peer = peers["seconds"].get(peer_id)
        ratio = peer / ours if ours and peer else None
        met = ratio >= target if target and ratio else None
        if target is not None:
            targets.append((what, "–" if ratio is None else f"{ratio:.2f}× the peer", f"≥ {target:g}×", met))
        lines.append(
            f"| {what} | {ms(ours)} | {peer_name} | {ms(peer)} | "
            f"{'–' if ratio is None else f'{ratio:.2f}×'} | {'–' if target is None else f'≥ {target:g}×'} | "
            f"{'' if target is None else verdict(met)} |"
        )
    lines += ["", "Ours only:", "", "| operation | ours (ms) |", "| --- | ---: |"]
    for ours_id, what in OURS:
        lines.append(f"| {what} | {ms(crit.get(ours_id))} |")
    notes = HERE / "NOTES.md"
    if notes.exists():
        lines += ["", notes.read_text().strip()]

    for title, command, about, rows in SECTIONS:
        lines += ["", f"## {title}", "", f"`{command}`. {about}", "", "| bench | what | median | target | met |",
                  "| --- | --- | ---: | ---: | :---: |"]
        for bench_id, what, target in rows:
            s = crit.get(bench_id)
            met = None if s is None or target is None else s < target
            if target is not None:
                targets.append((f"{what.strip('*')} (`{bench_id}`)", duration(s), f"< {duration(target)}", met))
            lines.append(
                f"| `{bench_id}` | {what} | {duration(s)} | "
                f"{'–' if target is None else '< ' + duration(target)} | {'' if target is None else verdict(met)} |"
            )
        if title.startswith("Offscreen"):
            for group, lo, hi in [("render_points_800x600/frame", 1_000_000, 5_000_000),
                                  ("render_lod_800x600/resting", 1_000_000, 10_000_000),
                                  ("render_lod_800x600/moving", 1_000_000, 10_000_000)]:
                a, b = crit.get(f"{group}/{lo}"), crit.get(f"{group}/{hi}")
                if a and b:
                    lines += ["", f"`{group}`: {b / a:.1f}× the time for {hi / lo:g}× the points."]

    lines += ["", "## App start-up (`tosc view --quit-after-frames 1`)", ""]
    if startup:
        walls = startup["wall_seconds"]
        first = startup["first_frame_ms"]
        med_first = statistics.median(first) / 1e3 if first else None
        lines += [
            f"The release binary opens the window under `{startup['display']}` on "
            f"`{startup['adapter']}` and closes it after its first frame, {len(walls)} times "
            "in a row. The DAE is not loaded at start-up (the Pipeline panel loads it on a "
            "worker when it first runs). First frame: the time from `app::run` to the end of "
            "the first frame's update, as the app logs it; wall: the whole process, start to exit.",
            "",
            "| | median | range |",
            "| --- | ---: | ---: |",
            f"| first frame | {duration(med_first)} | {duration(min(first) / 1e3)} – {duration(max(first) / 1e3)} |",
            f"| wall, process start to exit | {duration(statistics.median(walls))} | "
            f"{duration(min(walls))} – {duration(max(walls))} |",
        ]
        targets.append(("app start to first frame", duration(med_first), "< 1 s",
                        None if med_first is None else med_first < 1.0))
    else:
        lines += ["Not measured in this run (no display server: install `xvfb`)."]
        targets.append(("app start to first frame", "–", "< 1 s", None))

    for name, title, script in [
        ("batch.md", "Batch throughput and memory", "scripts/batch_throughput.sh"),
        ("huge.md", "Huge clouds", "scripts/huge_clouds.sh"),
    ]:
        lines += ["", f"## {title} (`{script}`)", ""]
        body = read(name)
        if body:
            # The scripts print their own "## Measured" headings; they sit under this one.
            lines += [re.sub(r"^## .*\n+", "", body.strip())]
        else:
            lines += ["Not measured in this run."]

    met = [t for t in targets if t[3]]
    table = [
        "## Targets",
        "",
        f"{len(met)} of {len(targets)} targets met in this run "
        f"({sum(t[3] is None for t in targets)} not measured).",
        "",
        "| target | measured | bar | met |",
        "| --- | ---: | ---: | :---: |",
    ] + [f"| {w} | {m} | {b} | {verdict(ok)} |" for w, m, b, ok in targets]
    i = lines.index("TARGETS_PLACEHOLDER")
    lines[i : i + 1] = table
    print("\n".join(lines))


if __name__ == "__main__":
    main()
