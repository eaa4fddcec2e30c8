"""This checkout's step speed against another revision's, side by side in one run.

A reorganisation must not slow the step. This prints the steps per second of

* one ``gymnasium.make("WairHusky-v0")`` env, random actions of scale 0.3 (episodes end and
  reset on the way, as in training), and
* the native vector env (``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``)
  at N = 32 robots, the same actions,

for this checkout (A) and for REV (B, checked out into a temporary git worktree), measured in
turns A B A B ... in fresh processes, and each round's ratio A / B with their median: above 1
means this checkout is faster. The machine is shared and noisy; the ratio of neighbouring
measurements is what to read. The first process of each tree compiles or loads its kernels
and is not counted.

    python benchmarks/bench_revision.py REV [--rounds 5] [--steps 4000]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

MEASURE = r"""
import json, sys, time
import gymnasium as gym
import numpy as np
import wair_gym

steps = int(sys.argv[1])
rng = np.random.default_rng(0)
out = {}
env = gym.make("WairHusky-v0", slope_deg=10.0)
env.reset(seed=0)
actions = 0.3 * rng.uniform(-1.0, 1.0, (steps, *env.action_space.shape)).astype(np.float32)
for a in actions[:200]:  # warm-up
    if any(env.step(a)[2:4]):
        env.reset()
t0 = time.perf_counter()
for a in actions:
    if any(env.step(a)[2:4]):
        env.reset()
out["single"] = steps / (time.perf_counter() - t0)
n = 32
vec = gym.make_vec("WairHusky-v0", num_envs=n, vectorization_mode="vector_entry_point",
                   slope_deg=10.0)
vec.reset(seed=0)
vsteps = max(steps // n, 50)
va = 0.3 * rng.uniform(-1.0, 1.0, (vsteps, n, *env.action_space.shape)).astype(np.float32)
for a in va[:10]:
    vec.step(a)
t0 = time.perf_counter()
for a in va:
    vec.step(a)
out["vector_32"] = vsteps * n / (time.perf_counter() - t0)
print("RESULT " + json.dumps({**out, "package": wair_gym.__file__}))
"""


def measure(tree: Path, steps: int) -> dict[str, float]:
    """One fresh process importing wair_gym from ``tree``."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    proc = subprocess.run(
        [sys.executable, "-c", MEASURE, str(steps)], cwd=tempfile.gettempdir(), env=env,
        capture_output=True, text=True, check=False,
    )
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"the measurement in {tree} failed:\n{proc.stderr[-2000:]}")
    result = json.loads(lines[-1][len("RESULT "):])
    if not str(result.pop("package")).startswith(str(tree)):
        raise RuntimeError(f"the measurement did not import wair_gym from {tree}")
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("rev", help="the git revision to compare against (e.g. a commit or tag)")
    parser.add_argument("--rounds", type=int, default=5, help="A B pairs counted (default 5)")
    parser.add_argument("--steps", type=int, default=4000, help="single-env steps per measurement")
    args = parser.parse_args()
    if args.rounds < 1 or args.steps < 500:
        parser.error(f"--rounds must be >= 1 and --steps >= 500, got {args.rounds}, {args.steps}")
    with tempfile.TemporaryDirectory(prefix="bench-revision-") as tmp:
        other = Path(tmp) / "rev"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(other),
                        args.rev], check=True)
        try:
            print("warming up (compiling or loading the kernels of both trees)", flush=True)
            measure(ROOT, 500)
            measure(other, 500)
            ratios: dict[str, list[float]] = {"single": [], "vector_32": []}
            for r in range(args.rounds):
                a, b = measure(ROOT, args.steps), measure(other, args.steps)
                for key in ratios:
                    ratios[key].append(a[key] / b[key])
                print(f"round {r + 1}: " + ", ".join(
                    f"{k} {a[k]:,.0f} vs {b[k]:,.0f} steps/s ({a[k] / b[k]:.3f})" for k in ratios
                ), flush=True)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(other)],
                           check=False)
    for key, values in ratios.items():
        print(f"{key}: this checkout / {args.rev} = {statistics.median(values):.3f} (median of "
              f"{len(values)}; min {min(values):.3f}, max {max(values):.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
