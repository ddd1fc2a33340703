"""The simulated grasp tests in PyBullet, the reference's engine, beside tosc's rapier3d set-up
(issue 16 §2): the same grasps, the same protocol, both verdicts per grasp.

For each YCB test object named, the mesh is turned to the project's y-up frame (as
src/eval/ycb.rs does), `tosc grasp` samples and refines K grasps on it with `--physics`
(rapier: hand pieces fixed, the object a 1 kg body of its V-HACD parts) and writes each
posed hand mesh; PyBullet then runs the reference's protocol on the same hand meshes
(REFERENCE-NOTES.md: the hand a static concave mesh, friction 3; the object PyBullet's
V-HACD decomposition, 1 kg, friction 3, restitution 0.5; gravity 9.8 along -y; dt 1/240,
150 solver iterations; displacement after 35 steps; six-direction: 500 N/m3 x volume along
each of +-x, +-y, +-z for 50 steps each, success below 2 cm in every direction).

Usage (scripts/pybullet_compare.sh installs PyBullet and runs this):
  python scripts/pybullet_six_direction.py --tosc BIN --ycb DIR [--k 10] [--objects ID ...]
Prints a Markdown table; writes nothing outside a temporary folder.
"""

import argparse
import json
import os
import struct
import subprocess
import sys
import tempfile

import numpy as np
import pybullet as pb

OBJECTS = ["025_mug", "024_bowl", "065-h_cups", "013_apple", "006_mustard_bottle", "033_spatula"]


def read_stl(path):
    """Triangles (n, 3, 3) of a binary or ASCII STL."""
    data = open(path, "rb").read()
    if len(data) >= 84:
        (n,) = struct.unpack("<I", data[80:84])
        if 84 + 50 * n == len(data):
            rec = np.frombuffer(data[84:], dtype=np.dtype([("n", "<3f4"), ("v", "<9f4"), ("a", "<u2")]))
            return rec["v"].reshape(-1, 3, 3).astype(np.float64)
    verts = [list(map(float, line.split()[1:4])) for line in data.decode().splitlines() if line.strip().startswith("vertex")]
    return np.array(verts, dtype=np.float64).reshape(-1, 3, 3)


def write_obj(path, tris):
    """An OBJ with shared vertices."""
    v, idx = np.unique(tris.reshape(-1, 3), axis=0, return_inverse=True)
    faces = idx.reshape(-1, 3) + 1
    with open(path, "w") as f:
        for p in v:
            f.write(f"v {p[0]:.7f} {p[1]:.7f} {p[2]:.7f}\n")
        for a, b, c in faces:
            f.write(f"f {a} {b} {c}\n")


def quiet(f):
    """Runs f with the process's stdout on /dev/null (V-HACD prints there from C)."""
    sys.stdout.flush()
    saved = os.dup(1)
    null = os.open(os.devnull, os.O_WRONLY)
    os.dup2(null, 1)
    try:
        return f()
    finally:
        os.dup2(saved, 1)
        os.close(null)
        os.close(saved)


def volume_and_centroid(tris):
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    v = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    vol = v.sum()
    return vol, ((a + b + c) / 4.0 * v[:, None]).sum(0) / vol


def simulate(obj_vhacd, hand_obj, volume, centroid):
    """(displacement cm, six-direction displacements cm) of one grasp in PyBullet."""
    pb.resetSimulation()
    pb.setGravity(0, -9.8, 0)
    pb.setPhysicsEngineParameter(fixedTimeStep=1.0 / 240.0, numSolverIterations=150)
    hand_col = pb.createCollisionShape(pb.GEOM_MESH, fileName=hand_obj, flags=pb.GEOM_FORCE_CONCAVE_TRIMESH)
    hand = pb.createMultiBody(0, hand_col)
    pb.changeDynamics(hand, -1, lateralFriction=3.0, restitution=0.0)
    col = pb.createCollisionShape(pb.GEOM_MESH, fileName=obj_vhacd)
    # The body's frame at the mesh's origin (basePosition is the frame's), its centre of mass
    # at the mesh's centroid (as rapier computes it from the parts): the position PyBullet
    # reports is the centre of mass's.
    body = pb.createMultiBody(1.0, col, basePosition=[0, 0, 0], baseInertialFramePosition=list(centroid))
    pb.changeDynamics(body, -1, lateralFriction=3.0, restitution=0.5)
    start, orn = pb.getBasePositionAndOrientation(body)

    def run(steps, force):
        pb.resetBasePositionAndOrientation(body, start, orn)
        pb.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0])
        for _ in range(steps):
            if force is not None:
                pos, _ = pb.getBasePositionAndOrientation(body)
                pb.applyExternalForce(body, -1, force, pos, pb.WORLD_FRAME)
            pb.stepSimulation()
        pos, _ = pb.getBasePositionAndOrientation(body)
        return 100.0 * float(np.linalg.norm(np.subtract(pos, start)))

    disp = run(35, None)
    f = 500.0 * volume
    six = [run(50, list(f * np.array(d))) for d in np.vstack([np.eye(3), -np.eye(3)])[[0, 3, 1, 4, 2, 5]]]
    return disp, six


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--tosc", required=True)
    ap.add_argument("--ycb", required=True)
    ap.add_argument("--k", type=int, default=10)
    ap.add_argument("--objects", nargs="*", default=OBJECTS)
    a = ap.parse_args()
    pb.connect(pb.DIRECT)
    rows, agree_all, n_all = [], 0, 0
    tot = {"rapier": 0, "pybullet": 0}
    dr, dp = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for oid in a.objects:
            tris = read_stl(os.path.join(a.ycb, f"{oid}.stl"))
            tris = tris[..., [0, 2, 1]] * np.array([1.0, 1.0, -1.0])  # (x, y, z) -> (x, z, -y)
            obj = os.path.join(tmp, f"{oid}.obj")
            write_obj(obj, tris)
            vhacd = os.path.join(tmp, f"{oid}_vhacd.obj")
            quiet(lambda: pb.vhacd(obj, vhacd, os.path.join(tmp, "vhacd.log")))
            out = os.path.join(tmp, oid)
            name = oid.split("_", 1)[1].replace("_", " ").replace("-", " ")
            subprocess.run(
                [a.tosc, "grasp", obj, "--object", obj, "--task", f"hold the {name}", "-k", str(a.k),
                 "--physics", "--up", "y", "-o", out, "-q"],
                check=True, stdout=subprocess.DEVNULL)
            report = json.load(open(os.path.join(out, "report.json")))
            volume, centroid = volume_and_centroid(tris)
            ok = {"rapier": 0, "pybullet": 0}
            agree = 0
            for g in report["grasps"]:
                k = g["k"]
                ply = os.path.join(out, f"grasp_{k:02d}.ply")
                hand_obj = os.path.join(out, f"grasp_{k:02d}.obj")
                subprocess.run([a.tosc, "convert", ply, hand_obj, "-q"], check=True, stdout=subprocess.DEVNULL)
                disp, six = simulate(vhacd, hand_obj, volume, centroid)
                r_ok = g["metrics"]["six_direction"]["success"]
                p_ok = max(six) < 2.0
                ok["rapier"] += r_ok
                ok["pybullet"] += p_ok
                agree += r_ok == p_ok
                dr.append(g["metrics"]["displacement_cm"])
                dp.append(disp)
            n = len(report["grasps"])
            rows.append((oid, n, 100 * ok["rapier"] / n, 100 * ok["pybullet"] / n, 100 * agree / n,
                         float(np.mean(dr[-n:])), float(np.mean(dp[-n:]))))
            agree_all += agree
            n_all += n
            for key in tot:
                tot[key] += ok[key]
            print(f"{oid}: done", file=sys.stderr)
    print(f"pybullet {pb.getAPIVersion()}; {n_all} grasps, K = {a.k} per object, `tosc grasp --physics` defaults")
    print()
    print("| object | grasps | six-direction success, rapier | PyBullet | same verdict | displacement cm, rapier | PyBullet |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]:.0f} % | {r[3]:.0f} % | {r[4]:.0f} % | {r[5]:.2f} | {r[6]:.2f} |")
    corr = float(np.corrcoef(dr, dp)[0, 1]) if len(dr) > 2 else float("nan")
    print(f"| all | {n_all} | {100 * tot['rapier'] / n_all:.1f} % | {100 * tot['pybullet'] / n_all:.1f} % | "
          f"{100 * agree_all / n_all:.1f} % | {np.mean(dr):.2f} | {np.mean(dp):.2f} |")
    print()
    print(f"displacement, per grasp: Pearson r = {corr:.2f} between the engines")


if __name__ == "__main__":
    main()
