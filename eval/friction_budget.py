"""How the stance feet spend their friction: along and across the walk, asked for and got.

    python eval/friction_budget.py --env WairHusky-v0 WairHusky3D-v0 --out FILE.json
        [--controller none] [--slope-deg 15] [--mu 0.35] [--episodes 3] [--seed 0]
        [--from-m 0.3] [--to-m 1.2]

Over every control step of seeded episodes in which the torso's COM is between ``--from-m`` and
``--to-m`` along the slope (every foot then stands on the incline), each stance foot's friction
force divided by its normal force is split into its component along the walk (the world x axis
projected onto the ground's tangent plane at the foot) and across it, for the force the trot's
stance fit asked for in that step (``TrotController.last_stance_forces_N``) and for the contact
force MuJoCo gave at its end. Prints, per environment, their means and spreads over the feet and
steps and the share of foot-steps whose friction use is within 5 % of mu. On a slope that
friction alone holds, the along part must average about tan(slope); what is spent across the
walk or unevenly between the feet is what a trot loses before it slides.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from wair_gym.cli.flags import Flags, command_summary, report
from wair_gym.core.quantities import episodes_rule, mu_rule, seed_rule, slope_deg_rule
from wair_gym.core.validation import Rule, choice_rule, real_rule
from wair_gym.envs.registration import gym_env_id_rule

CONTROLLERS = ("none", "collocation", "mpc")


@dataclass(frozen=True)
class BudgetConfig:
    out: str
    """JSON file of the statistics and these settings (written atomically)."""
    envs: tuple[str, ...] = ("WairHusky-v0", "WairHusky3D-v0")
    """Environment ids, each measured on the same seeded episodes."""
    controller: str = "none"
    """The thrust: none (the trot alone), collocation or mpc."""
    slope_deg: float = 15.0
    """Inclination of the ramp (deg)."""
    mu: float = 0.35
    """Friction coefficient of the ramp."""
    episodes: int = 3
    """Episodes per environment (seeds seed .. seed + episodes - 1)."""
    seed: int = 0
    """Seed of the first episode."""
    from_m: float = 0.3
    """Start of the measured stretch: COM distance along the slope (m)."""
    to_m: float = 1.2
    """End of the measured stretch (m)."""

    RULES: ClassVar[dict[str, Rule]] = {
        "controller": choice_rule(CONTROLLERS), "slope_deg": slope_deg_rule, "mu": mu_rule,
        "episodes": episodes_rule, "seed": seed_rule, "from_m": real_rule(None),
        "to_m": real_rule(None),
    }
    """The project's rule of each quantity (:mod:`wair_gym.core.quantities`), by field."""

    def __post_init__(self) -> None:
        for name, rule in self.RULES.items():
            object.__setattr__(self, name, rule(name, getattr(self, name)))
        object.__setattr__(self, "envs", tuple(gym_env_id_rule("envs", e) for e in self.envs))
        if not self.from_m < self.to_m:
            raise ValueError(f"from_m must be below the stretch's end (--to-m), got {self.from_m} "
                             f"and {self.to_m}")
        if not self.envs:
            raise ValueError("envs must name at least one environment id, got none")


FLAGS = Flags(BudgetConfig, names={"envs": "--env"}, choices={"controller": CONTROLLERS},
              metavars={"out": "FILE", "envs": "ID"})
"""The config's flags (``slope_deg`` -> ``--slope-deg``)."""


def split_along_across(force_N: np.ndarray, normal: np.ndarray) -> tuple[float, float, float]:
    """(normal force, friction force along the walk, across it) of ``force_N`` on a foot whose
    ground has the unit ``normal``; along is world x projected onto the tangent plane."""
    fn = float(force_N @ normal)
    along_dir = np.array([1.0, 0.0, 0.0]) - normal[0] * normal
    along_dir /= np.linalg.norm(along_dir)
    across_dir = np.cross(normal, along_dir)
    return fn, float(force_N @ along_dir), float(force_N @ across_dir)


def measure(env_id: str, cfg: BudgetConfig) -> dict[str, Any]:
    """The statistics of one environment (see the module docstring)."""
    import gymnasium as gym
    from tqdm import tqdm

    from wair_gym.controllers import make_baseline
    from wair_gym.evaluation.metrics import CONE_SATURATION_LEVEL

    env = gym.make(env_id, slope_deg=cfg.slope_deg, mu=cfg.mu)
    base = env.unwrapped
    controller = make_baseline(cfg.controller)
    rows: dict[str, list[float]] = {k: [] for k in (
        "asked_along", "asked_across", "got_along", "got_across", "got_ratio")}
    climbed = 0
    for i in tqdm(range(cfg.episodes), desc=f"{env_id} {cfg.controller}", leave=False):
        obs, _ = env.reset(seed=cfg.seed + i)
        controller.reset(base)
        done = False
        while not done:
            obs, _, term, trunc, info = env.step(controller.act(obs, base))
            done = term or trunc
            if not cfg.from_m <= info["distance_along_slope_m"] <= cfg.to_m:
                continue
            contacts = base._contacts
            asked = base.trot.last_stance_forces_N  # what this step's stance fit asked for
            for leg in np.flatnonzero(contacts.in_contact & (contacts.normal_force_N > 1.0)):
                foot = base.data.site_xpos[base.index.foot_sites[leg]]
                normal = np.asarray(base.ground.normal_at(float(foot[0]), float(foot[1])))
                fn, along, across = split_along_across(contacts.grf_world_N[leg], normal)
                rows["got_along"].append(along / fn)
                rows["got_across"].append(across / fn)
                rows["got_ratio"].append(float(contacts.mu_eff[leg]))
                if asked[leg].any():
                    fn_a, along_a, across_a = split_along_across(asked[leg], normal)
                    rows["asked_along"].append(along_a / fn_a)
                    rows["asked_across"].append(across_a / fn_a)
        climbed += bool(info["is_success"])
    env.close()
    arrays = {k: np.asarray(v) for k, v in rows.items()}
    out: dict[str, Any] = {"env": env_id, "climbed": climbed, "episodes": cfg.episodes,
                           "foot_steps": int(arrays["got_along"].size)}
    for kind in ("asked", "got"):
        along, across = arrays[f"{kind}_along"], arrays[f"{kind}_across"]
        out[kind] = {"along_mean": float(along.mean()), "along_std": float(along.std()),
                     "across_rms": float(np.sqrt(np.mean(across**2)))} if along.size else {}
    ratio = arrays["got_ratio"]
    # At the limit as the evaluation's cone saturation counts it.
    out["at_limit_frac"] = (
        float(np.mean(ratio > CONE_SATURATION_LEVEL * cfg.mu)) if ratio.size else 0.0
    )
    return out


def check(cfg: BudgetConfig) -> None:
    """Refuse an environment its arguments do not make, before any work (the config checked
    each value)."""
    import gymnasium as gym

    for env_id in cfg.envs:
        gym.make(env_id, slope_deg=cfg.slope_deg, mu=cfg.mu).close()


def print_table(cfg: BudgetConfig, results: list[dict[str, Any]]) -> None:
    print(f"{cfg.controller}, {cfg.slope_deg} deg, mu {cfg.mu}, COM {cfg.from_m}-{cfg.to_m} m "
          f"along the slope, |f_t| / f_n split along and across the walk:")
    print(f"{'env':>18} {'climbed':>8} {'asked along':>14} {'across rms':>10} "
          f"{'got along':>14} {'across rms':>10} {'at limit':>8}")
    for r in results:
        a, g = r["asked"], r["got"]
        if not a or not g:
            print(f"{r['env']:>18} {r['climbed']:>4}/{r['episodes']:<3} no foot-step in the "
                  "measured stretch")
            continue
        print(f"{r['env']:>18} {r['climbed']:>4}/{r['episodes']:<3} "
              f"{a['along_mean']:6.3f} ± {a['along_std']:5.3f} {a['across_rms']:10.3f} "
              f"{g['along_mean']:6.3f} ± {g['along_std']:5.3f} {g['across_rms']:10.3f} "
              f"{r['at_limit_frac']:8.2f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="friction_budget", description=command_summary(__doc__))
    FLAGS.add_to(ap)
    args = ap.parse_args(argv)
    try:
        cfg = FLAGS.build(args)
        cfg = dataclasses.replace(cfg, out=str(Path(cfg.out).resolve()))
        check(cfg)
    except ValueError as exc:
        return report("friction_budget", str(exc))
    from wair_gym.runs.atomic import atomic_write_json

    results = [measure(env_id, cfg) for env_id in cfg.envs]
    print_table(cfg, results)
    atomic_write_json(cfg.out, {"config": asdict(cfg), "results": results})
    print(f"wrote {cfg.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
