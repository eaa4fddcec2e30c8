"""``wair-eval``: seeded episodes of baselines and policies through a WairHusky environment.

    wair-eval --controller none collocation mpc --slope-deg 30 --mu 0.35 --episodes 5 --seed 0 \
        --out results/eval

writes ``DIR/metrics.json`` (per controller: every metric's mean, std, min and max over episodes),
``DIR/episodes.json`` (per episode), ``DIR/config.json`` and ``DIR/comparison.png``, and prints a
comparison table.

``--controller policy --policy RUN`` loads the run's safe policy artefact (``final_policy.json``
and its ``.safetensors``; nothing is unpickled) and refuses a policy trained on another ``--env``.
A run folder with only the SB3 zip and pickles is refused unless ``--trust-pickle`` (which loads
them: unpickling can run code, so only for folders one trusts); ``wair-export RUN --format safe
--trust-pickle`` converts such a run once.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from wair_gym._validation import check_range
from wair_gym.atomic import atomic_write_json
from wair_gym.controllers.base import Controller, NoThrustController
from wair_gym.envs.randomization import TASKS, DomainRandomization
from wair_gym.envs.registration import ENV_IDS
from wair_gym.evaluation.metrics import METRIC_NAMES
from wair_gym.evaluation.runner import ControllerResult, run_episodes
from wair_gym.field_docs import field_docs
from wair_gym.training.config import POLICY_KINDS

CONTROLLERS: tuple[str, ...] = ("none", "collocation", "mpc", "policy")



@dataclass(frozen=True)
class EvalConfig:
    """One evaluation run."""

    controllers: tuple[str, ...] = ("none", "collocation")
    """Which controllers to run, from CONTROLLERS."""
    env_id: str = "WairHusky-v1"
    """Registered environment id."""
    task: str = "nominal"
    """Named domain randomisation (``wair_gym.envs.randomization.TASKS``): "nominal" or
    "robust" (friction, slope, mass, thrust gain, EDF lag, pushes and sensor noise drawn per
    episode from its seed, the same for every controller)."""
    slope_deg: float = 30.0
    """Incline angle, degrees."""
    mu: float = 0.35
    """Ground friction coefficient (the controllers plan with it)."""
    ground_mu: float | None = None
    """Actual ground friction, unknown to the controllers (robustness test); None: ``mu``."""
    body_mass_scale: float = 1.0
    """Torso mass multiplier the controllers do not know about (robustness test)."""
    push_force_N: float = 0.0
    """Magnitude of random horizontal pushes (0 = none); pushes start with probability 0.02 per
    control step and last 0.1 s."""
    episodes: int = 5
    """Episodes per controller; episode i uses seed + i."""
    seed: int = 0
    """First seed."""
    policy_dir: str | None = None
    """Training run folder for the ``policy`` controller."""
    policy_kind: str = "final"
    """Which of the run's policies: final (after PPO), bc (cloned), dagger or latest (the last
    checkpoint)."""
    trust_pickle: bool = False
    """Load the policy's SB3 zip and pickled normalisation (they can run code when unpickled)
    instead of its safe artefact; only for run folders one trusts."""
    out: str = "results/eval"
    """Output folder."""
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    """Extra environment keyword arguments."""

    def __post_init__(self) -> None:
        for c in self.controllers:
            if c not in CONTROLLERS:
                raise ValueError(f"--controller {c!r} is not one of {', '.join(CONTROLLERS)}")
        if not self.controllers:
            raise ValueError("--controller needs at least one of " + ", ".join(CONTROLLERS))
        if self.env_id not in ENV_IDS:
            raise ValueError(f"--env must be one of {', '.join(ENV_IDS)}; got {self.env_id!r}")
        if self.task not in TASKS:
            raise ValueError(f"--task must be one of {', '.join(TASKS)}; got {self.task!r}")
        check_range("--slope-deg", self.slope_deg, 0.0, 90.0, high_inclusive=False)
        check_range("--mu", self.mu, 0.0, None, low_inclusive=False)
        if self.ground_mu is not None:
            check_range("--ground-mu", self.ground_mu, 0.0, None, low_inclusive=False)
        check_range("--mass-scale", self.body_mass_scale, 0.1, 10.0)
        check_range("--push-N", self.push_force_N, 0.0, 1000.0)
        if int(self.episodes) != self.episodes or self.episodes < 1:
            raise ValueError(f"--episodes must be a positive integer, got {self.episodes!r}")
        if "policy" in self.controllers and not self.policy_dir:
            raise ValueError("--controller policy needs --policy RUN_DIR")
        if self.policy_kind not in POLICY_KINDS:
            raise ValueError(
                f"--policy-kind must be one of {', '.join(POLICY_KINDS)}; got {self.policy_kind!r}"
            )
        if self.policy_dir and not Path(self.policy_dir).is_dir():
            raise ValueError(f"--policy {self.policy_dir!r} is not a folder")

    def env_kwargs_resolved(self) -> dict[str, Any]:
        kw: dict[str, Any] = {"slope_deg": self.slope_deg, "mu": self.mu, **self.env_kwargs}
        given = kw.pop("domain_randomization", None)
        dr: dict[str, Any] = (
            TASKS[self.task].as_dict() if given is None
            else DomainRandomization.from_mapping(given).as_dict()
        )
        if self.ground_mu is not None:
            dr["friction_mu"] = (self.ground_mu, self.ground_mu)
        if self.body_mass_scale != 1.0:
            dr["body_mass_scale"] = (self.body_mass_scale, self.body_mass_scale)
        if self.push_force_N > 0.0:
            dr.update(push_force_N=(self.push_force_N, self.push_force_N), push_probability=0.02)
        if dr != DomainRandomization().as_dict():
            kw["domain_randomization"] = dr
        return kw


def make_controller(name: str, cfg: EvalConfig) -> Controller:
    """Build a controller by name (model-based ones plan for the nominal robot and ramp)."""
    if name == "none":
        return NoThrustController()
    if name == "collocation":
        from wair_gym.controllers.collocation import CollocationController

        return CollocationController()
    if name == "mpc":
        from wair_gym.controllers.mpc import MPCController

        return MPCController()
    if name == "policy":
        from wair_gym.controllers.policy import PolicyController

        assert cfg.policy_dir is not None
        return PolicyController(cfg.policy_dir, which=cfg.policy_kind,
                                trust_pickle=cfg.trust_pickle, env_id=cfg.env_id)
    raise ValueError(f"unknown controller {name!r}; allowed: {', '.join(CONTROLLERS)}")


def format_table(results: list[ControllerResult]) -> str:
    head = f"{'metric':24s}" + "".join(f"{r.name:>22s}" for r in results)
    lines = [head, "-" * len(head)]
    for m in METRIC_NAMES:
        row = f"{m:24s}"
        for r in results:
            s = r.summary[m]
            row += f"{s['mean']:>13.3f} ± {s['std']:<6.3f}"
        lines.append(row)
    return "\n".join(lines)


def evaluate(
    cfg: EvalConfig, progress: bool = True, controllers: list[Controller] | None = None
) -> list[ControllerResult]:
    """Run every controller of ``cfg`` (``controllers``: already built ones) and write the
    results into ``cfg.out``.

    Every controller is built before any episode runs, so a policy that cannot be loaded (or is
    refused) stops the evaluation before any work.
    """
    from wair_gym.evaluation.plots import plot_comparison

    if controllers is None:
        controllers = [make_controller(name, cfg) for name in cfg.controllers]
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(out / "config.json", asdict(cfg))
    kwargs = cfg.env_kwargs_resolved()
    results = []
    for controller in controllers:
        results.append(run_episodes(controller, cfg.env_id, kwargs, cfg.episodes, cfg.seed,
                                    progress=progress))
    atomic_write_json(out / "metrics.json", {r.name: r.summary for r in results})
    atomic_write_json(out / "episodes.json", {r.name: r.episodes for r in results})
    plot_comparison(results, cfg.mu, out / "comparison.png")
    return results


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="wair-eval", description=__doc__.splitlines()[0])
    ap.add_argument("--controller", nargs="+", default=["none", "collocation"], metavar="NAME",
                    help=f"controllers to run: {', '.join(CONTROLLERS)}")
    ap.add_argument("--env", default=EvalConfig.env_id, help="environment id")
    ap.add_argument("--task", default=EvalConfig.task, choices=tuple(TASKS),
                    help="named domain randomisation drawn per seeded episode")
    ap.add_argument("--slope-deg", type=float, default=30.0)
    ap.add_argument("--mu", type=float, default=0.35)
    ap.add_argument("--ground-mu", type=float, default=None,
                    help="actual ground friction, unknown to the controllers")
    ap.add_argument("--mass-scale", type=float, default=1.0,
                    help="torso mass multiplier unknown to the controllers")
    ap.add_argument("--push-N", type=float, default=0.0, help="random push magnitude, N")
    ap.add_argument("--episodes", type=int, default=5)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--policy", default=None, help="training run folder (for --controller policy)")
    ap.add_argument("--policy-kind", default=EvalConfig.policy_kind,
                    help="final, bc, dagger or latest: which of the run's policies")
    ap.add_argument("--trust-pickle", action="store_true",
                    help=field_docs(EvalConfig)["trust_pickle"])
    ap.add_argument("--out", default="results/eval")
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = EvalConfig(
            controllers=tuple(args.controller), env_id=args.env, task=args.task,
            slope_deg=args.slope_deg,
            mu=args.mu, ground_mu=args.ground_mu, body_mass_scale=args.mass_scale, push_force_N=args.push_N,
            episodes=args.episodes, seed=args.seed, policy_dir=args.policy,
            policy_kind=args.policy_kind, trust_pickle=args.trust_pickle, out=args.out,
        )
        controllers = [make_controller(name, cfg) for name in cfg.controllers]
    except (ValueError, FileNotFoundError) as exc:
        print(f"wair-eval: error: {exc}", file=sys.stderr)
        return 2
    results = evaluate(cfg, progress=not args.quiet, controllers=controllers)
    print(format_table(results))
    print(f"\nwrote {Path(cfg.out) / 'metrics.json'} and comparison.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
