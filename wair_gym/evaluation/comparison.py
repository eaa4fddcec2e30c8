"""One table of several evaluations on the same seeded episodes: the main job's comparison.

The baselines and the policies are evaluated by separate ``wair-eval`` runs (so the baselines are
not evaluated again when only the training changes); both write ``metrics.json`` for the same
scenarios. :func:`compare` puts them side by side by controller role (``none``, ``collocation``,
``mpc``, ``cloned``, ``fine-tuned``) and scenario, by success, thrust energy and smallest normal
force; :func:`write` saves it as JSON, Markdown and a figure.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from wair_gym.runs.atomic import atomic_savefig, atomic_write_json, atomic_write_text

COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("success_rate", "success", "{:.0%}"),
    ("thrust_energy", "thrust energy [N^2 s]", "{:,.0f}"),
    ("min_normal_force_N", "smallest normal force [N]", "{:.2f}"),
    ("thrust_saturation_frac", "steps with a fan at its limit", "{:.0%}"),
)
"""(metric, heading, format) of every column, for each scenario."""
ROLES: tuple[str, ...] = ("none", "collocation", "mpc", "cloned", "fine-tuned")
"""The rows, in this order (others after them)."""


def scenario_metrics(path: Path) -> dict[str, dict[str, Any]]:
    """``{scenario: {controller: summary}}`` of a ``wair-eval`` metrics.json (one scenario's file
    holds ``{controller: summary}``; it is named ``headline`` then)."""
    data = json.loads(Path(path).read_text())
    if data and all(isinstance(v, Mapping) and "success_rate" in v for v in data.values()):
        return {"headline": data}
    return data


def compare(
    baselines: Mapping[str, Mapping[str, Any]],
    policies: Mapping[str, Mapping[str, Any]],
    roles: Mapping[str, str],
) -> dict[str, Any]:
    """The comparison of ``baselines`` and ``policies`` (each ``{scenario: {controller:
    summary}}``), the policies named by ``roles`` (``{name in the results: role}``); a scenario
    must be in both."""
    if set(baselines) != set(policies):
        raise ValueError(
            f"the baselines were evaluated on {sorted(baselines)} and the policies on "
            f"{sorted(policies)}: not the same scenarios"
        )
    out: dict[str, Any] = {}
    for scenario, base in baselines.items():
        rows: dict[str, dict[str, float]] = {}
        named = {**{n: n for n in base}, **{n: roles[n] for n in policies[scenario] if n in roles}}
        for name, role in named.items():
            summary = base[name] if name in base else policies[scenario][name]
            rows[role] = {m: float(summary[m]["mean"]) for m, _, _ in COLUMNS}
            rows[role]["episodes"] = float(summary["episodes"]["count"])
        order = [r for r in ROLES if r in rows] + [r for r in rows if r not in ROLES]
        out[scenario] = {r: rows[r] for r in order}
    return out


def to_markdown(comparison: Mapping[str, Any]) -> str:
    """One Markdown table per scenario."""
    parts = []
    for scenario, rows in comparison.items():
        episodes = int(next(iter(rows.values()))["episodes"])
        head = "| controller | " + " | ".join(h for _, h, _ in COLUMNS) + " |"
        lines = [f"### {scenario} ({episodes} seeded episodes per controller)", "", head,
                 "|" + " --- |" * (len(COLUMNS) + 1)]
        for role, r in rows.items():
            lines.append(f"| {role} | " + " | ".join(f.format(r[m]) for m, _, f in COLUMNS) + " |")
        parts.append("\n".join(lines))
    return "\n\n".join(parts) + "\n"


def to_text(comparison: Mapping[str, Any]) -> str:
    """The comparison as a terminal table: a row per controller, per scenario its success,
    thrust energy and smallest normal force."""
    scenarios = list(comparison)
    roles = list(next(iter(comparison.values())))
    width = 14
    head1 = f"{'':<12}" + "".join(f"{s:^{3 * width}}" for s in scenarios)
    head2 = f"{'controller':<12}" + "".join(
        f"{'success':>{width}}{'thrust N^2 s':>{width}}{'min f_n N':>{width}}" for _ in scenarios
    )
    lines = [head1, head2, "-" * len(head2)]
    for role in roles:
        cells = "".join(
            "".join(f"{f.format(comparison[s][role][m]):>{width}}" for m, _, f in COLUMNS)
            for s in scenarios
        )
        lines.append(f"{role:<12}{cells}")
    return "\n".join(lines)


def plot(comparison: Mapping[str, Any], title: str, path: Path) -> Path:
    """Success and thrust energy of every controller, one group of bars per scenario."""
    scenarios = list(comparison)
    roles = list(next(iter(comparison.values())))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    width = 0.8 / len(roles)
    for k, role in enumerate(roles):
        xs = [i + (k - (len(roles) - 1) / 2) * width for i in range(len(scenarios))]
        for ax, metric, scale in ((axes[0], "success_rate", 100.0), (axes[1], "thrust_energy", 1.0)):
            ax.bar(xs, [comparison[s][role][metric] * scale for s in scenarios], width,
                   label=role)
    for ax, label in ((axes[0], "success [%]"), (axes[1], "thrust energy [N^2 s]")):
        ax.set_xticks(range(len(scenarios)), scenarios)
        ax.set_ylabel(label)
    axes[0].set_ylim(0, 105)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(roles), fontsize="small")
    fig.suptitle(title, fontsize="medium")
    fig.tight_layout(rect=(0.0, 0.08, 1.0, 1.0))
    atomic_savefig(fig, path, dpi=110)
    plt.close(fig)
    return Path(path)


def write(comparison: Mapping[str, Any], meta: Mapping[str, Any], folder: Path,
          stem: str = "comparison") -> dict[str, Path]:
    """``stem``.json (the comparison and ``meta``), .md and .png in ``folder``."""
    folder = Path(folder)
    paths = {"json": folder / f"{stem}.json", "md": folder / f"{stem}.md",
             "png": folder / f"{stem}.png"}
    atomic_write_json(paths["json"], {**meta, "scenarios": comparison}, sort_keys=False)
    atomic_write_text(paths["md"], to_markdown(comparison))
    plot(comparison, str(meta.get("title", "")), paths["png"])
    return paths
