#!/usr/bin/env python3
"""Per-iteration time of criterion's fastest sample for every benchmark of the last run.

On a shared machine the mean includes time the benchmark spent preempted; each criterion
sample averages thousands of iterations, so the fastest sample is the best estimate of an idle
machine. Usage: runtime/core/scripts/criterion_min.py [CARGO_TARGET_DIR]   (default: target)
"""
import glob
import json
import os
import sys

root = os.path.join(sys.argv[1] if len(sys.argv) > 1 else "target", "criterion")
for path in sorted(glob.glob(os.path.join(root, "*", "*", "new", "sample.json"))):
    sample = json.load(open(path))
    per_iter = sorted(t / i for t, i in zip(sample["times"], sample["iters"]))
    name = os.path.relpath(os.path.dirname(os.path.dirname(path)), root)
    print(f"{name:32s} min {per_iter[0] / 1e3:9.3f} µs   median {per_iter[len(per_iter) // 2] / 1e3:9.3f} µs")
