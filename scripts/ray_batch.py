#!/usr/bin/env python3
"""Runs a `tosc batch` as Ray tasks, one shard each, then merges the shards.

Every task runs `tosc batch ARGS... --shard I/N -o RUN_DIR` on whichever node Ray gives it;
RUN_DIR must be on a file system all nodes share (the shards write their case folders
there, each file atomically). When every shard is done, `tosc batch --merge RUN_DIR -o
RUN_DIR` writes the one report. A failed shard is reported and the others still merge; run
the script again with `--resume` among the batch arguments to finish it.

    python scripts/ray_batch.py --address 127.0.0.1:6379 --shards 8 -o /shared/run -- \
        --benchmark ycb:2 --grasps 10

Needs PyPI `ray` (pinned in scripts/ray-requirements.txt) and the `tosc` binary on every
node (`--tosc PATH`, default `tosc` on PATH).
"""

import argparse
import json
import subprocess
import sys

import ray


def run_shard(tosc, batch_args, index, count, run_dir):
    """One shard; returns its JSON summary, or raises with tosc's error."""
    cmd = [tosc, "batch", *batch_args, "--shard", f"{index}/{count}", "-o", run_dir,
           "--json", "--quiet"]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"shard {index}/{count} failed: {done.stderr.strip()}")
    return json.loads(done.stdout)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--address", default="auto",
                   help="the Ray cluster (default: auto, the one this node belongs to)")
    p.add_argument("--shards", type=int, required=True, help="shards, one Ray task each")
    p.add_argument("--cpus-per-shard", type=float, default=1.0)
    p.add_argument("--tosc", default="tosc", help="the tosc binary on every node")
    p.add_argument("-o", "--output", required=True, help="the shared run directory")
    p.add_argument("batch_args", nargs=argparse.REMAINDER,
                   help="after --: tosc batch's inputs and parameters")
    a = p.parse_args()
    batch_args = a.batch_args[1:] if a.batch_args[:1] == ["--"] else a.batch_args
    if a.shards < 1:
        p.error("--shards must be at least 1")

    ray.init(address=a.address, log_to_driver=False)
    task = ray.remote(num_cpus=a.cpus_per_shard, max_retries=0)(run_shard)
    refs = [task.remote(a.tosc, batch_args, i, a.shards, a.output) for i in range(a.shards)]
    failed = 0
    for i, ref in enumerate(refs):
        try:
            s = ray.get(ref)["summary"]
            print(f"shard {i}/{a.shards}: {s['cases'] - s['missing']} case(s) reported",
                  file=sys.stderr)
        except Exception as e:  # a shard's failure is reported, the rest still merge
            failed += 1
            print(f"shard {i}/{a.shards}: {e}", file=sys.stderr)
    ray.shutdown()

    merged = subprocess.run([a.tosc, "batch", "--merge", a.output, "-o", a.output, "--json"],
                            capture_output=True, text=True, check=False)
    if merged.returncode != 0:
        print(merged.stderr.strip(), file=sys.stderr)
        return 1
    print(merged.stdout.strip())
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
