"""Tables of an evaluation: CSV for analysis, Markdown for a paper, text for the terminal.

Every table has one row per (scenario, controller) and reads the summaries of
:func:`wair_gym.evaluation.metrics.aggregate` (mean, std, min, max over the seeded episodes).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import dataclass

from wair_gym.evaluation.metrics import METRIC_NAMES
from wair_gym.evaluation.suites import Scenario, Suite

Summary = dict[str, dict[str, float]]
"""One controller's :func:`~wair_gym.evaluation.metrics.aggregate`."""

COLUMNS: dict[str, tuple[str, str]] = {
    "success_rate": ("success", "count"),
    "distance_along_slope_m": ("distance along slope [m]", ".2f"),
    "foot_slip_m": ("stance-foot slip [m]", ".3f"),
    "max_mu_eff": ("max mu_eff", ".3f"),
    "cone_saturation_frac": ("cone saturation", ".3f"),
    "min_normal_force_N": ("min normal force [N]", ".2f"),
    "thrust_energy": ("thrust energy [N^2 s]", ".0f"),
    "edf_peak_command_frac": ("peak EDF command / limit", ".2f"),
    "thrust_saturation_frac": ("thrust saturation", ".3f"),
    "falls": ("falls", "count"),
    "return": ("return", ".1f"),
}
"""Markdown heading and number format of each metric; "count" shows k/N episodes (a mean of
0/1 outcomes), the others mean ± std."""


@dataclass(frozen=True)
class ScenarioResults:
    """Every controller's summary on one scenario's episodes."""

    scenario: Scenario
    """The scenario the episodes were run on."""
    summaries: dict[str, Summary]
    """Controller name -> summary, in the order the controllers ran."""


def _metrics(rows: Sequence[ScenarioResults]) -> list[str]:
    names = list(METRIC_NAMES)
    if any("return" in s for r in rows for s in r.summaries.values()):
        names.append("return")
    return names


def to_csv(rows: Sequence[ScenarioResults]) -> str:
    """One line per (scenario, controller): its episodes and seeds, then every metric's mean,
    std, min and max (empty where a controller has no return)."""
    names = _metrics(rows)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["scenario", "controller", "episodes", "first_seed",
                *(f"{m}_{stat}" for m in names for stat in ("mean", "std", "min", "max"))])
    for r in rows:
        for controller, s in r.summaries.items():
            w.writerow([r.scenario.name, controller, r.scenario.episodes, r.scenario.seed,
                        *(repr(s[m][stat]) if m in s else ""
                          for m in names for stat in ("mean", "std", "min", "max"))])
    return buf.getvalue()


def _cell(summary: Summary, metric: str, episodes: int) -> str:
    if metric not in summary:
        return "-"
    fmt = COLUMNS[metric][1]
    s = summary[metric]
    if fmt == "count":
        return f"{round(s['mean'] * episodes)}/{episodes}"
    return f"{s['mean']:{fmt}} ± {s['std']:{fmt}}"


def _uniform(rows: Sequence[ScenarioResults]) -> bool:
    return len({(r.scenario.episodes, r.scenario.seed) for r in rows}) == 1


def caption(rows: Sequence[ScenarioResults], env_id: str, suite: Suite | None = None) -> str:
    """What the table shows: the scenario (or the suite), the episodes and seeds, and the env."""
    first = rows[0].scenario
    if len(rows) == 1:
        head = (f"{first.describe()}: {first.episodes} seeded episodes per controller "
                f"({first.seeds()})")
    else:
        what = f"{suite.name}: {suite.description}; " if suite and suite.description else (
            f"{suite.name}: " if suite else "")
        each = (f"{first.episodes} seeded episodes per controller in each ({first.seeds()})"
                if _uniform(rows) else "the episodes and seeds of each in its row")
        head = f"{what}{len(rows)} scenarios, {each}"
    return (f"{head}, the same for every controller; {env_id}. Mean ± standard deviation over "
            "the episodes.")


def to_markdown(rows: Sequence[ScenarioResults], env_id: str, suite: Suite | None = None) -> str:
    """A Markdown table with its caption: controllers as rows (after a scenario column when
    there are several scenarios, and their episodes when those differ), metrics as columns."""
    names = _metrics(rows)
    many = len(rows) > 1
    per_row = many and not _uniform(rows)
    head = (["scenario"] if many else []) + (["episodes (seeds)"] if per_row else [])
    head += ["controller"] + [COLUMNS[m][0] for m in names]
    lines = [f"Table: {caption(rows, env_id, suite)}", "", "| " + " | ".join(head) + " |",
             "| " + " | ".join("---" for _ in head) + " |"]
    for r in rows:
        sc = r.scenario
        for controller, s in r.summaries.items():
            cells = [sc.name] if many else []
            cells += [f"{sc.episodes} ({sc.seed}-{sc.seed + sc.episodes - 1})"] if per_row else []
            cells += [controller] + [_cell(s, m, sc.episodes) for m in names]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def to_text(summaries: dict[str, Summary]) -> str:
    """A terminal table of one scenario: metrics as rows, controllers as columns."""
    names = list(METRIC_NAMES) + (["return"] if any("return" in s for s in summaries.values()) else [])
    width = max([22, *(len(n) + 2 for n in summaries)])
    head = f"{'metric':24s}" + "".join(f"{n:>{width}s}" for n in summaries)
    lines = [head, "-" * len(head)]
    for m in names:
        row = f"{m:24s}"
        for s in summaries.values():
            cell = f"{s[m]['mean']:.3f} ± {s[m]['std']:.3f}" if m in s else "-"
            row += f"{cell:>{width}s}"
        lines.append(row)
    return "\n".join(lines)
