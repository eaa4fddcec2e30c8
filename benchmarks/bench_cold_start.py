"""Cold start: the first ``gym.make`` + ``reset`` + ``step`` of a fresh process on an empty
kernel cache (what a new installation pays once), against the same in a fresh process once the
cache is filled (every later process), side by side in one run.

Each measurement is a new Python process with ``NUMBA_CACHE_DIR`` pointing at a folder of this
run: empty for the cold one, the one the cold process filled for the warm ones. The target is
at most 15 s cold on 2 cores.

``--also-opt LEVEL`` adds, after the warm runs, a cold start with numba's ``NUMBA_OPT=LEVEL``
(LLVM's optimisation level; 0: none) on another empty cache, and prints its ratio to the first
cold start (at the level this shell gives, numba's default 3 unless set): how much of the first
compile is LLVM's optimisation.

    python benchmarks/bench_cold_start.py [--warm-runs 3] [--also-opt 0]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

from wair_gym.cli.flags import command_summary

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


OPT_LEVELS = ("0", "1", "2", "3")


def run(cache: str, opt: str | None = None) -> dict[str, float]:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache}
    if opt is not None:
        env["NUMBA_OPT"] = opt
    out = subprocess.run([sys.executable, "-c", PROBE], env=env, capture_output=True, text=True,
                         check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=command_summary(__doc__))
    ap.add_argument("--warm-runs", type=int, default=3)
    ap.add_argument("--also-opt", default=None, help=f"one of {', '.join(OPT_LEVELS)}")
    args = ap.parse_args()
    if args.warm_runs < 1:
        raise SystemExit(f"--warm-runs must be a positive integer, got {args.warm_runs}")
    if args.also_opt is not None and args.also_opt not in OPT_LEVELS:
        raise SystemExit(f"--also-opt must be one of {', '.join(OPT_LEVELS)}, got {args.also_opt!r}")
    with tempfile.TemporaryDirectory() as cache:
        cold = run(cache)
        warm = [run(cache) for _ in range(args.warm_runs)]
    rows = [("cold (empty cache)", cold)]
    opt_cold = None
    if args.also_opt is not None:
        with tempfile.TemporaryDirectory() as cache:
            opt_cold = run(cache, args.also_opt)
        rows.append((f"cold, NUMBA_OPT={args.also_opt}", opt_cold))
    best = min(warm, key=lambda w: w["total_s"])
    rows.append((f"warm (best of {len(warm)})", best))
    for name, r in rows:
        print(f"{name:22s} import {r['import_s']:5.1f} s  make+reset {r['make_reset_s']:5.1f} s  "
              f"first step {r['step_s']:5.1f} s  total {r['total_s']:5.1f} s")
    print(f"{'cold / warm':22s} {cold['total_s'] / best['total_s']:.0f}x   "
          f"(target: cold at most 15 s; measured {cold['total_s']:.0f} s)")
    if opt_cold is not None:
        print(f"{'NUMBA_OPT=' + args.also_opt + ' / first':22s} "
              f"{opt_cold['total_s'] / cold['total_s']:.2f}   (its cold start over the first one)")


if __name__ == "__main__":
    main()
