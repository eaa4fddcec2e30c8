"""Drive WairHusky episodes with a policy exported by ``wair-export --format onnx``.

    python examples/run_onnx.py policy.onnx --episodes 5 --seed 0 --slope-deg 30 --mu 0.35

The policy needs only numpy and onnxruntime (:func:`onnx_policy`): observation normalisation,
the actor and the action clipping are inside the file. The environment is this package's.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

import numpy as np
import onnxruntime as ort


def onnx_policy(path: str) -> Callable[[np.ndarray], np.ndarray]:
    """Raw observations (N, obs_dim) or (obs_dim,) -> the actions the environment takes."""
    session = ort.InferenceSession(path, providers=["CPUExecutionProvider"])

    def act(obs: np.ndarray) -> np.ndarray:
        o = np.asarray(obs, dtype=np.float32)
        batch = o[None] if o.ndim == 1 else o
        action = session.run(["action"], {"obs": batch})[0]
        return action[0] if o.ndim == 1 else action

    return act


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policy", help="ONNX file written by wair-export")
    ap.add_argument("--env", default="WairHusky-v1")
    ap.add_argument("--episodes", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--slope-deg", type=float, default=30.0)
    ap.add_argument("--mu", type=float, default=0.35)
    args = ap.parse_args()

    import gymnasium as gym

    import wair_gym  # noqa: F401  (registers the environments)

    act = onnx_policy(args.policy)
    env = gym.make(args.env, slope_deg=args.slope_deg, mu=args.mu)
    for i in range(args.episodes):
        obs, _ = env.reset(seed=args.seed + i)
        episode_return, done, info = 0.0, False, {}
        while not done:
            obs, reward, terminated, truncated, info = env.step(act(obs))
            episode_return += float(reward)
            done = terminated or truncated
        print(f"episode {i}: return {episode_return:.6f}, success {bool(info['is_success'])}")
    env.close()


if __name__ == "__main__":
    main()
