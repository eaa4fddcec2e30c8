"""Cold start: the first ``gym.make`` + ``reset`` + ``step`` of a fresh process on an empty
kernel cache (what a new installation pays once), against the same in a fresh process once the
cache is filled (every later process), side by side in one run.

Each measurement is a new Python process with ``NUMBA_CACHE_DIR`` pointing at a folder of this
run: empty for the cold one, the one the cold process filled for the warm ones. The target is
at most 15 s cold on 2 cores.

    python benchmarks/bench_cold_start.py [--warm-runs 3]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

PROBE = """
import json, time
t0 = time.perf_counter()
import gymnasium as gym, numpy as np, wair_gym
t1 = time.perf_counter()
env = gym.make("WairHusky-v0")
env.reset(seed=0)
t2 = time.perf_counter()
env.step(np.zeros(env.action_space.shape, dtype=np.float32))
t3 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "make_reset_s": t2 - t1, "step_s": t3 - t2, "total_s": t3 - t0}))
"""


def run(cache: str) -> dict[str, float]:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache}
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--warm-runs", type=int, default=3)
    args = ap.parse_args()
    if args.warm_runs < 1:
        raise SystemExit(f"--warm-runs must be a positive integer, got {args.warm_runs}")
    with tempfile.TemporaryDirectory() as cache:
        cold = run(cache)
        warm = [run(cache) for _ in range(args.warm_runs)]
    best = min(warm, key=lambda w: w["total_s"])
    for name, r in [("cold (empty cache)", cold), (f"warm (best of {len(warm)})", best)]:
        print(f"{name:22s} import {r['import_s']:5.1f} s  make+reset {r['make_reset_s']:5.1f} s  "
              f"first step {r['step_s']:5.1f} s  total {r['total_s']:5.1f} s")
    print(f"{'cold / warm':22s} {cold['total_s'] / best['total_s']:.0f}x   "
          f"(target: cold at most 15 s; measured {cold['total_s']:.0f} s)")


if __name__ == "__main__":
    main()
