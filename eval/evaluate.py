"""Seeded comparison of the baselines and a trained policy (the ``wair-eval`` command).

    python eval/evaluate.py --controller none collocation mpc --slope-deg 30 --mu 0.35 \
        --episodes 5 --seed 0 --out results/eval
    python eval/evaluate.py --controller collocation policy --policy results/train --out results/eval
    python eval/evaluate.py --suite sweep --controller none collocation mpc --out results/sweep

Every option is described by ``--help``; see wair_gym.evaluation for the Python API.
"""

import sys

from wair_gym.cli.evaluate import main

if __name__ == "__main__":
    sys.exit(main())
