"""The baselines under the disturbances the MPC is built for: lower friction, a heavier body
(unknown to the planners) and random pushes, each written to its own folder.

    python eval/robustness.py --out results/robustness --episodes 5
"""

import argparse
import sys
from pathlib import Path

from wair_gym.cli.evaluate import main as evaluate
from wair_gym.cli.flags import command_summary

CASES: dict[str, list[str]] = {
    "nominal": [],
    "ground_mu_0.30": ["--ground-mu", "0.30"],
    "mass_+10pct": ["--mass-scale", "1.1"],
    "push_15N": ["--push-N", "15"],
}


def main() -> int:
    ap = argparse.ArgumentParser(description=command_summary(__doc__))
    ap.add_argument("--out", default="results/robustness")
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    for name, extra in CASES.items():
        print(f"== {name}")
        rc = evaluate([
            "--controller", "none", "collocation", "mpc", "--episodes", str(args.episodes),
            "--seed", str(args.seed), "--out", str(Path(args.out) / name), "--quiet", *extra,
        ])
        if rc != 0:
            return rc
    return 0


if __name__ == "__main__":
    sys.exit(main())
