"""Success against thrust energy for every controller of wair-eval results, the target shaded.

How a set of trained policies (one per training seed, say) stands against the planners and a
target:

    python eval/success_vs_thrust.py --out FILE.png --results DIR [DIR ...] [--reference mpc]
        [--min-success 0.96] [--max-thrust-ratio 1.3]

Each ``DIR`` is one scenario's ``wair-eval --out`` folder (its ``metrics.json``). Folders of the
same episodes can be drawn together (the policies of two evaluations, say); a controller found
in two of them must have the same results there. The target region (success at least
``--min-success``, thrust energy at most ``--max-thrust-ratio`` times the ``--reference``
controller's) is shaded, the policies outside it are labelled by their run folder, and the
policies' mean and spread are drawn. Prints a row per controller, the policies' mean and
spread, and how many of them are in the target region.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wair_gym.cli.flags import Flags, command_summary, report

POLICY_PREFIX = "policy:"


@dataclass(frozen=True)
class PlotConfig:
    """One figure of success against thrust energy."""

    out: str
    """PNG file to write (atomically)."""
    results: tuple[str, ...] = ()
    """wair-eval --out folders, one scenario each, all of the same episodes."""
    reference: str = "mpc"
    """The controller whose thrust energy the target is measured against."""
    min_success: float = 0.96
    """Least success of the target (a fraction)."""
    max_thrust_ratio: float = 1.3
    """Most thrust energy of the target, as a multiple of the reference's."""

    def __post_init__(self) -> None:
        if not self.results:
            raise ValueError("results must name at least one wair-eval folder, got none")
        if not 0.0 <= self.min_success <= 1.0:
            raise ValueError(f"min_success must be in [0, 1], got {self.min_success}")
        if not self.max_thrust_ratio > 0.0:
            raise ValueError(f"max_thrust_ratio must be positive, got {self.max_thrust_ratio}")
        if not self.out.endswith(".png"):
            raise ValueError(f"out must be a .png file, got {self.out!r}")


FLAGS = Flags(PlotConfig, metavars={"out": "FILE.png", "results": "DIR"})
"""The config's flags (``min_success`` -> ``--min-success``)."""


@dataclass(frozen=True)
class Point:
    """One controller's mean success and thrust energy on the episodes."""

    name: str
    success_rate: float
    thrust_energy: float

    @property
    def is_policy(self) -> bool:
        return self.name.startswith(POLICY_PREFIX)


def read_points(dirs: list[Path]) -> list[Point]:
    """Every controller of the folders' ``metrics.json``, in order, each name once (a name met
    again must have the same values: the same controller on the same episodes)."""
    points: dict[str, Point] = {}
    for d in dirs:
        path = Path(d) / "metrics.json"
        if not path.is_file():
            raise ValueError(f"{str(d)!r} has no metrics.json (a wair-eval --out folder of one "
                             "scenario is needed)")
        for name, metrics in json.loads(path.read_text()).items():
            if "success_rate" not in metrics or "thrust_energy" not in metrics:
                raise ValueError(f"{str(path)!r}: {name!r} has no success_rate and thrust_energy "
                                 "(a folder of several scenarios? pass one scenario's folder)")
            p = Point(name, metrics["success_rate"]["mean"], metrics["thrust_energy"]["mean"])
            if name in points and points[name] != p:
                raise ValueError(f"{name!r} differs between the folders: {points[name]} and {p}")
            points[name] = p
    return list(points.values())


def in_target(p: Point, reference: Point, min_success: float, max_thrust_ratio: float) -> bool:
    """Whether ``p`` climbs at least ``min_success`` with at most ``max_thrust_ratio`` times
    the reference's thrust energy."""
    # Success rates are counts over the episodes: a float's last bit must not decide.
    return (p.success_rate >= min_success - 1e-9
            and p.thrust_energy <= max_thrust_ratio * reference.thrust_energy)


def draw(points: list[Point], reference: Point, min_success: float, max_thrust_ratio: float,
         out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.0, 4.8))
    limit = max_thrust_ratio * reference.thrust_energy
    right = 1.1 * max(max(p.thrust_energy for p in points), limit)
    ax.axhline(100 * min_success, color="0.5", lw=0.8, zorder=1)
    ax.axvline(limit, color="0.5", lw=0.8, zorder=1)
    ax.fill_between([0.0, limit], 100 * min_success, 101, color="tab:green", alpha=0.12,
                    zorder=1, label=f"target: >= {100 * min_success:.0f} %, <= "
                                    f"{max_thrust_ratio:g} x {reference.name}'s thrust")
    policies = [p for p in points if p.is_policy]
    if policies:
        ax.scatter([p.thrust_energy for p in policies], [100 * p.success_rate for p in policies],
                   color="tab:blue", zorder=3, label=f"trained policies ({len(policies)})")
        success = np.array([100 * p.success_rate for p in policies])
        energy = np.array([p.thrust_energy for p in policies])
        ax.errorbar([energy.mean()], [success.mean()], xerr=[energy.std()], yerr=[success.std()],
                    fmt="D", color="navy", capsize=3, zorder=4, label="their mean +- std")
        # Points closer than a label's size share one label.
        labels: dict[tuple[int, int], tuple[Point, list[str]]] = {}
        for p in policies:
            if not in_target(p, reference, min_success, max_thrust_ratio):
                spot = (round(p.thrust_energy / (0.03 * right)), round(100 * p.success_rate))
                labels.setdefault(spot, (p, []))[1].append(p.name.split(":")[1])
        for first, names in labels.values():
            ax.annotate(", ".join(names), (first.thrust_energy, 100 * first.success_rate),
                        textcoords="offset points", xytext=(-6, -10), fontsize=7,
                        color="tab:blue")
    for p in points:
        if not p.is_policy:
            ax.scatter([p.thrust_energy], [100 * p.success_rate], marker="s", color="tab:red",
                       zorder=3)
            ax.annotate(p.name, (p.thrust_energy, 100 * p.success_rate),
                        textcoords="offset points", xytext=(5, -10), fontsize=8, color="tab:red")
    ax.set_xlim(0.0, right)
    ax.set_ylim(min(100 * p.success_rate for p in points) - 5, 101)
    ax.set_xlabel("thrust energy [N^2 s]")
    ax.set_ylabel("success [%]")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="success_vs_thrust", description=command_summary(__doc__))
    FLAGS.add_to(ap)
    args = ap.parse_args(argv)
    try:
        cfg = FLAGS.build(args)
        cfg = dataclasses.replace(cfg, out=str(Path(cfg.out).resolve()))
        points = read_points([Path(d) for d in cfg.results])
        by_name = {p.name: p for p in points}
        if cfg.reference not in by_name:
            raise ValueError(f"--reference {cfg.reference!r} is not among the controllers: "
                             f"{', '.join(by_name)}")
    except ValueError as exc:
        return report("success_vs_thrust", str(exc))
    reference = by_name[cfg.reference]
    for p in points:
        mark = "in the target" if p.is_policy and in_target(
            p, reference, cfg.min_success, cfg.max_thrust_ratio) else ""
        print(f"{p.name:32s} {100 * p.success_rate:5.0f} % {p.thrust_energy:8.1f} N^2 s "
              f"{p.thrust_energy / reference.thrust_energy:5.2f} x {reference.name}  {mark}")
    policies = [p for p in points if p.is_policy]
    if policies:
        success = np.array([p.success_rate for p in policies])
        ratio = np.array([p.thrust_energy for p in policies]) / reference.thrust_energy
        inside = sum(in_target(p, reference, cfg.min_success, cfg.max_thrust_ratio)
                     for p in policies)
        print(f"{len(policies)} policies: success {100 * success.mean():.1f} +- "
              f"{100 * success.std():.1f} %, thrust {ratio.mean():.2f} +- {ratio.std():.2f} x "
              f"{reference.name}'s ({ratio.min():.2f}-{ratio.max():.2f}); {inside} in the target")
    draw(points, reference, cfg.min_success, cfg.max_thrust_ratio, Path(cfg.out))
    print(f"wrote {cfg.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
