"""Behaviour cloning on an expert dataset, then PPO fine-tuning (the ``wair-train`` command).

    python train/train_bc_ppo.py --env WairHusky-v0 --experts results/experts/dataset.npz \
        --out results/train --seed 0 --bc-epochs 50 --ppo-timesteps 200000

Every option is described by ``--help``; see wair_gym.training for the Python API.
"""

import sys

from wair_gym.cli.train import main

if __name__ == "__main__":
    sys.exit(main())
