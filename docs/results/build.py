"""The results pages and the README's headline table, written from ``docs/results/data/*.json``.

    python docs/results/build.py            # write the pages (the manual's build also does)
    python docs/results/build.py --readme   # rewrite the README's headline table
    python docs/results/build.py --check    # exit 1 if the README's table is not the data's

Every number on a results page comes from a data file that :mod:`measure` wrote by running a
command, and each table says that file's date, commit, machine, command and seeds. A family with
no data file says that it has not been measured for this release.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
DATA = HERE / "data"
REPO = HERE.parents[1]
README = REPO / "README.md"
HEADLINE_START = "<!-- headline table: written by docs/results/build.py --readme -->"
HEADLINE_END = "<!-- end of headline table -->"
HISTORY = ("`docs/results/history.md` in the repository (figures of earlier releases, each with "
           "the commit and date that wrote it) and the README of release 0.1.0 "
           "(`git show 262fa80:README.md`), whose figures were measured on earlier code")


def load() -> dict[str, dict[str, Any]]:
    """Every data file, by measurement name."""
    return {p.stem: json.loads(p.read_text()) for p in sorted(DATA.glob("*.json"))}


# --- formatting ---------------------------------------------------------------------------------


def num(x: float, digits: int = 3) -> str:
    """``x`` with ``digits`` significant digits, thousands separated, no exponent below 1e-3."""
    if x == 0:
        return "0"
    if abs(x) < 1e-3:
        return f"{x:.0e}"
    text = f"{x:,.{digits}g}"
    if "e" in text:
        text = f"{x:,.0f}"
    return text


def fixed(x: float, decimals: int = 3) -> str:
    """``x`` with a fixed number of decimals (for fractions and coefficients)."""
    return f"{x:.{decimals}f}"


def mean_std(metric: dict[str, float], digits: int = 3) -> str:
    return f"{num(metric['mean'], digits)} ± {num(metric['std'], 2)}"


def seeds_text(seeds: list[int]) -> str:
    if not seeds:
        return "none (deterministic)"
    if seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 2:
        return f"{seeds[0]}-{seeds[-1]}"
    return ", ".join(map(str, seeds))


def sources(records: list[dict[str, Any]]) -> list[str]:
    """The provenance of each record, one paragraph each."""
    out: list[str] = []
    for r in records:
        out += [provenance(r), ""]
    return out


def table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(lines)


def provenance(record: dict[str, Any]) -> str:
    """Where a table's numbers come from."""
    m = record["machine"]
    load = m["load_average_before"]
    # A run recorded after it finished (measure.py --adopt) has no load measured before it.
    load_text = f" (load average {', '.join(str(x) for x in load)} before)" if load else ""
    changed = " (with local changes to `wair_gym/`)" if record["code_differs_from_commit"] else ""
    adopted = " (recorded from its finished run folder)" if load is None else ""
    source = f"`docs/results/data/{record['name']}.json`"
    return (f"*{record['title']}.* Measured {record['date']} at commit "
            f"`{record['commit'][:10]}`{changed}, wair-gym {m['packages'].get('wair-gym')}, on "
            f"{m['cores']} cores of an {m['cpu']}{load_text}, Python "
            f"{m['python']}, mujoco {m['packages'].get('mujoco')}, numba "
            f"{m['packages'].get('numba')}; command `{record['command']}`; seeds "
            f"{seeds_text(record['seeds'])}; {num(record['wall_time_s'], 3)} s wall time{adopted}. "
            f"Data: {source}.")


# --- the families -------------------------------------------------------------------------------

CONTROLLER_NAMES = {"none": "the trot alone (no thrust)", "collocation": "collocation plan, open loop",
                    "mpc": "MPC (re-planning)"}


def _plan_rows(records: list[dict[str, Any]]) -> str:
    rows = []
    for r in records:
        s = r["outputs"]["summary.json"]
        slope = s["thrust_mean_slope_frame_N"]
        rows.append([
            f"`{r['command']}`",
            "yes" if s["converged"] else "no", str(s["iterations"]),
            num(s["solve_time_s"], 2), num(s["objective"], 4), num(s["max_defect_recomputed"], 1),
            fixed(s["max_mu_eff"]), num(s["min_normal_force_N"], 3),
            f"{num(slope['parallel'], 3)} / {num(slope['into_slope'], 3)}"
            + (f" / {num(slope['lateral'], 2)}" if "lateral" in slope else ""),
            num(s["thrust_slope_ratio_to_analytic_min"], 3),
        ])
    return table(["command", "converged", "IPOPT iterations", "solve [s]", "objective",
                  "largest defect", "max mu_eff", "min normal force [N]",
                  "mean thrust on the slope: up / into (/ across) [N]", "x analytic minimum"], rows)


def collocation_page(data: dict[str, dict[str, Any]]) -> list[str]:
    r = data["collocation-headline"]
    s = r["outputs"]["summary.json"]
    return [
        _plan_rows([r]), "", provenance(r), "",
        "What the plan needs without its thrust: the same motion with the thrust wrench set to "
        "zero, its stance forces chosen to stay as close to their cones as possible "
        f"(`no_thrust_*` of `summary.json`: {s['no_thrust_grf_choice']}).", "",
        table(["quantity", "with the plan's thrust", "the same motion without thrust"], [
            ["largest mu_eff = abs(f_t) / f_n of a stance foot", num(s["max_mu_eff"], 3),
             num(s["no_thrust_max_mu_eff"], 3)],
            ["smallest stance normal force [N]", num(s["min_normal_force_N"], 3),
             num(s["no_thrust_min_normal_force_N"], 3)],
            ["ground friction mu / f_min [N]", f"{num(s['mu'])} / {num(s['f_min_N'])}", ""],
        ]), "", "From the same run and data file as the table above.", "",
    ]


def _controller_rows(record: dict[str, Any]) -> list[list[str]]:
    """One row per controller of an evaluation, in the order the command named them."""
    metrics = record["outputs"]["metrics.json"]
    rows = []
    named = record["outputs"]["config.json"]["controllers"]
    # The policies (policy:<run>:<kind>) in the order of the metrics, where "policy" stands.
    order = [n for c in named for n in ([c] if c != "policy" else
                                        [k for k in metrics if k.startswith("policy:")])]
    for name in order:
        m = metrics[name]
        n = int(m["episodes"]["count"])
        rows.append([CONTROLLER_NAMES.get(name, name),
                     f"{round(m['success_rate']['mean'] * n)}/{n}",
                     mean_std(m["distance_along_slope_m"]), mean_std(m["foot_slip_m"]),
                     mean_std(m["cone_saturation_frac"]), mean_std(m["min_normal_force_N"]),
                     mean_std(m["thrust_energy"]), fixed(m["edf_peak_command_frac"]["max"], 2),
                     f"{round(m['falls']['mean'] * n)}/{n}", mean_std(m["return"])])
    return rows


CONTROLLER_HEADER = ["controller", "success", "distance along slope [m]", "stance-foot slip [m]",
                     "cone saturation", "min normal force [N]", "thrust energy [N^2 s]",
                     "largest EDF command / limit", "falls", "return"]


def _sweep_table(record: dict[str, Any]) -> str:
    metrics = record["outputs"]["metrics.json"]
    scenarios = record["outputs"]["config.json"]["suite"]["scenarios"]
    slopes = sorted({s["slope_deg"] for s in scenarios})
    mus = sorted({s["mu"] for s in scenarios})
    by = {(s["slope_deg"], s["mu"]): metrics[s["name"]] for s in scenarios}
    controllers = record["outputs"]["config.json"]["controllers"]
    rows = []
    for slope in slopes:
        row = [f"{num(slope)} deg"]
        for mu in mus:
            m = by[(slope, mu)]
            row.append(", ".join(
                f"{round(m[c]['success_rate']['mean'] * m[c]['episodes']['count'])}/"
                f"{int(m[c]['episodes']['count'])}" for c in controllers)
                + f"; {num(m[controllers[-1]]['thrust_energy']['mean'], 3)}")
        rows.append(row)
    return "\n".join([
        f"Each cell: the successes of {', '.join(controllers)}, then the thrust energy "
        f"[N^2 s] of {controllers[-1]}.", "",
        table(["slope", *[f"mu {num(mu)}" for mu in mus]], rows)])


def baselines_page(data: dict[str, dict[str, Any]]) -> list[str]:
    r = data["baselines-headline"]
    out = ["### The headline ramp", "",
           table(CONTROLLER_HEADER, _controller_rows(r)), "",
           provenance(r), ""]
    if "baselines-robust" in data:
        r = data["baselines-robust"]
        out += ["### The robust task", "",
                table(CONTROLLER_HEADER, _controller_rows(r)), "",
                provenance(r), ""]
    if "baselines-sweep" in data:
        r = data["baselines-sweep"]
        out += ["### Slope x friction", "", _sweep_table(r), "", provenance(r), ""]
    return out


def threed_page(data: dict[str, dict[str, Any]]) -> list[str]:
    records = [data[k] for k in ("collocation-3d-headline", "collocation-3d-turned20") if k in data]
    rows = []
    for r in records:
        s = r["outputs"]["summary.json"]
        rows.append([f"`{r['command']}`", num(s["ramp_yaw_deg"]), num(s["path_slope_deg"], 3),
                     num(s["cross_slope_deg"], 3), num(s["thrust_max_abs_roll_moment_Nm"], 3),
                     num(s["thrust_max_abs_yaw_moment_Nm"], 3),
                     " to ".join(num(x, 3) for x in s["hip_frontal_range_deg"])])
    return ["### The 3-D collocation plan", "", _plan_rows(records), "",
            "What the third dimension adds: the roll and yaw moments of the thrust, and the hip "
            "frontal joints of the real legs that put the feet where the plan has them:", "",
            table(["command", "ramp yaw [deg]", "path slope [deg]", "cross-slope [deg]",
                   "largest roll moment [N m]", "largest yaw moment [N m]",
                   "hip frontal angles [deg]"], rows), "",
            *sources(records), *_threed_mujoco(data)]


def _threed_mujoco(data: dict[str, dict[str, Any]]) -> list[str]:
    if "3d-mujoco-headline" not in data:
        return []
    r = data["3d-mujoco-headline"]
    return ["### The 3-D robot in MuJoCo", "",
            table(CONTROLLER_HEADER, _controller_rows(r)), "",
            provenance(r), ""]


def edf_page(data: dict[str, dict[str, Any]]) -> list[str]:
    keys = ("collocation-headline", "edf-weak-fans", "edf-weak-fans-limited")
    records = [data[k] for k in keys if k in data]
    rows = []
    for r in records:
        s = r["outputs"]["summary.json"]
        peak = s["edf_peak_command_fraction"]
        rows.append([f"`{r['command']}`", str(s["iterations"]), num(s["objective"], 6),
                     " / ".join(fixed(v) for v in peak.values()),
                     num(s["edf_max_wrench_error"], 2),
                     fixed(s["edf_min_norm_max_load_fraction"])])
    peak_names = " / ".join(records[0]["outputs"]["summary.json"]["edf_peak_command_fraction"])
    return [table(["command", "IPOPT iterations", "objective",
                   f"EDF peak command / limit ({peak_names})", "wrench the EDFs miss",
                   "least-norm split's peak"], rows), "",
            *sources(records)]


def feasibility_page(data: dict[str, dict[str, Any]]) -> list[str]:
    r = data["feasibility-plans"]
    f = r["outputs"]["feasibility.json"]
    cells = f["cells"]
    slopes = sorted({c["slope_deg"] for c in cells})
    mus = sorted({c["mu"] for c in cells})
    by = {(c["slope_deg"], c["mu"]): c["result"] for c in cells}
    rows = []
    for slope in slopes:
        row = [f"{num(slope)} deg"]
        for mu in mus:
            res = by[(slope, mu)]
            st, plan = res["statics"], res.get("plan", {})
            if st["holds_without_thrust"]:
                text = "no thrust needed"
            else:
                text = f"{num(st['min_thrust_N'], 3)} N"
            if plan:
                text += ("; plan " + plan["status"]
                         + (f", {num(plan['thrust_mean_slope_norm_N'], 3)} N" if
                            plan["status"] == "found" and not st["holds_without_thrust"] else ""))
            row.append(text)
        rows.append(row)
    counts = f["counts"]
    return [
        "Each cell: the smallest static thrust that holds the robot on that slope and friction "
        "(`wair_gym.core.statics`), then whether the collocation problem has a plan and the plan's "
        "mean thrust on the incline.", "",
        table(["slope", *[f"mu {num(mu)}" for mu in mus]], rows), "",
        f"Of {counts['cells']} cells, {counts['holds_without_thrust']} need no thrust "
        f"(tan(slope) <= mu), {counts['within_thrust_limit']} are within the fans' thrust, and the "
        f"collocation problem has a plan in {counts['plan_found']} "
        f"({counts['plan_refused']} refused, {counts['plan_failed']} failed).", "",
        provenance(r), "",
    ]


LEARNING = tuple(f"learning-main-seed{seed}" for seed in (0, 1, 2))
"""The main job's data files, one per training seed (``measure.py``)."""
LEARNING_3D = tuple(f"learning-3d-seed{seed}" for seed in range(5))
"""The 3-D recipe's data files, one per training seed; the page shows those measured."""


def _comparison(record: dict[str, Any]) -> dict[str, Any]:
    return record["outputs"]["comparison.json"]["scenarios"]


def _stage_minutes(record: dict[str, Any]) -> str:
    """How long each stage of a pipeline run took, from its stage records."""
    import datetime as dt

    parts = []
    for name, rec in record["outputs"]["stages.json"].items():
        took = (dt.datetime.fromisoformat(rec["finished"])
                - dt.datetime.fromisoformat(rec["started"])).total_seconds()
        parts.append(f"{name} {num(took, 2)} s")
    return ", ".join(parts)


def learning_rows(records: list[dict[str, Any]], scenario: str) -> list[list[str]]:
    """Per controller: its success and thrust energy in every seed's run, their mean, and the
    thrust energy against the MPC's on the same episodes."""
    rows = []
    roles = list(_comparison(records[0])[scenario])
    for role in roles:
        success = [_comparison(r)[scenario][role]["success_rate"] for r in records]
        energy = [_comparison(r)[scenario][role]["thrust_energy"] for r in records]
        mpc = [_comparison(r)[scenario]["mpc"]["thrust_energy"] for r in records]
        ratio = [e / m for e, m in zip(energy, mpc, strict=True) if m > 0]
        mean_s = sum(success) / len(success)
        std_s = (sum((x - mean_s) ** 2 for x in success) / len(success)) ** 0.5
        rows.append([
            role, " / ".join(f"{x:.0%}" for x in success), f"{mean_s:.0%} ± {std_s:.0%}",
            " / ".join(num(x, 3) for x in energy),
            " / ".join(fixed(x, 2) for x in ratio) if role not in ("none", "mpc") else "",
        ])
    return rows


def saturation_rows(records: list[dict[str, Any]], scenario: str) -> list[list[str]]:
    """Per controller: the fraction of its steps with a fan at its limit, in every seed's run."""
    rows = []
    for role in _comparison(records[0])[scenario]:
        values = [_comparison(r)[scenario][role].get("thrust_saturation_frac") for r in records]
        if all(v is not None for v in values):
            rows.append([role, " / ".join(f"{v:.0%}" for v in values)])
    return rows


def per_seed_tables(records: list[dict[str, Any]], saturation: bool) -> list[str]:
    """Every scenario's table of the comparisons of ``records`` (one per training seed), and
    with ``saturation`` the steps with a fan at its limit."""
    out: list[str] = []
    for scenario in _comparison(records[0]):
        episodes = int(next(iter(_comparison(records[0])[scenario].values()))["episodes"])
        out += [f"### {scenario} ({episodes} episodes per controller)", "", table(
            ["controller", "success per seed", "mean ± std", "thrust energy [N^2 s] per seed",
             "thrust / MPC's"], learning_rows(records, scenario)), ""]
        rows = saturation_rows(records, scenario) if saturation else []
        if rows:
            out += [table(["controller", "steps with a fan at its limit, per seed"], rows), ""]
    return out


def learning3d_page(data: dict[str, dict[str, Any]]) -> list[str]:
    records = [data[k] for k in LEARNING_3D if k in data]
    seeds = " / ".join(str(r["seeds"][0]) for r in records)
    out = [
        f"{len(records)} runs of `wair-pipeline --preset robust3d --seed S`, one per training "
        "seed: experts, cloning, DAgger (the 3-D MPC labelling) and PPO on the 3-D robust task "
        "(`WairHusky3D-v3`, the robust task on ramps turned 0-30 deg), then every controller on "
        "the same seeded episodes of the `comparison3d` suite (the same episodes in every "
        f"run). Success and thrust energy per seed ({seeds}), their mean and spread, the thrust "
        "energy over the MPC's on the same episodes, and the steps with a fan at its limit.", "",
    ]
    out += per_seed_tables(records, saturation=True)
    videos = (("3d-policy-turned20", "climb_3d_policy_turned.mp4"),
              ("3d-policy-sideways-push", "push_3d_policy_sideways.mp4"))
    for key, video in videos:
        if key in data:
            r = data[key]
            out += [f"### {r['title']}", "", table(CONTROLLER_HEADER, _controller_rows(r)), "",
                    f"The video of its first episode: `docs/videos/{video}` (the command with "
                    "`--video`).", "", provenance(r), ""]
    out += ["### Time", ""]
    for r in records:
        copied = " (its baselines copied from the first seed's run)" if r.get(
            "baselines_copied") else ""
        out += [f"- seed {r['seeds'][0]}: {num(r['wall_time_s'], 3)} s of stages{copied}; "
                f"{_stage_minutes(r)}."]
    out += ["", *sources(records)]
    return out


def learning_page(data: dict[str, dict[str, Any]]) -> list[str]:
    records = [data[k] for k in LEARNING]
    out = [
        "Three runs of the main job, `wair-pipeline --seed S` (its default preset, `robust`), one "
        "per training seed: experts, cloning, DAgger and PPO on the robust task, then every "
        "controller on the same seeded episodes of the comparison suite (the same episodes in "
        "every run). Success and thrust energy per seed (0 / 1 / 2), their mean and spread, and "
        "the thrust energy over the MPC's on the same episodes.", "",
    ]
    out += per_seed_tables(records, saturation=False)
    out += ["### Time", ""]
    for r in records:
        out += [f"- seed {r['seeds'][0]}: {num(r['wall_time_s'], 3)} s wall time"
                + (" on an empty kernel cache (the first run)" if r.get("environment") else "")
                + f"; {_stage_minutes(r)}."]
    out += ["", *sources(records)]
    return out


@dataclass(frozen=True)
class Family:
    key: str
    title: str
    intro: str
    needs: tuple[str, ...]
    """The data files its page is written from (all must exist for it to count as measured)."""
    render: Callable[[dict[str, dict[str, Any]]], list[str]] | None
    not_measured: str = ""
    """What this release did not measure in the family (said on the page)."""


FAMILIES: tuple[Family, ...] = (
    Family("collocation", "Collocation: the paper's scenario",
           "The Hermite-Simpson collocation optimiser on the sagittal HROM, the paper's "
           "scenario: a flat run-up, then {slope_distance_m} m up a {slope_deg} deg incline with "
           "mu {mu} in {final_time_s} s ({doc}`../concepts`).",
           ("collocation-headline",), collocation_page),
    Family("baselines", "MuJoCo baselines",
           "The model-based controllers in MuJoCo: the trot alone, the open-loop collocation "
           "plan and the MPC on the headline ramp, on the robust task and over slopes x "
           "friction. Within a table every controller meets the same seeded episodes "
           "({doc}`../commands/wair-eval`).",
           ("baselines-headline",), baselines_page,
           "the whole robust suite (the measurement above runs fewer of its episodes), the disturbance "
           "scenarios (pushes, lower friction, a heavier body) and the per-EDF environments"),
    Family("learning", "What learning adds",
           "Behaviour cloning, DAgger and PPO against the planners, on the robust task, the "
           "headline and disturbances no training draws as such.", LEARNING, learning_page,
           "longer training recipes, PPO from scratch and the headline preset"),
    Family("learning3d", "Learning in 3-D",
           "The 3-D recipe: experts, cloning, DAgger with the 3-D MPC as labeller and PPO on the "
           "3-D robust task, against the 3-D planners on the same seeded episodes.",
           LEARNING_3D[:1], learning3d_page,
           "training seeds 3 and 4 (three of five were run), the training cost of PPO from "
           "scratch against the recipe"),
    Family("3d", "3-D",
           "The 3-D HROM's collocation plan, on the straight headline ramp and turned from the "
           "walk (`--ramp-yaw-deg`), and the 3-D robot in MuJoCo.",
           ("collocation-3d-headline", "collocation-3d-turned20"), threed_page,
           "the turned suite in MuJoCo, the 3-D ids before v2, 3-D experts and policies"),
    Family("edf", "EDF allocation",
           "How the plan's wrench is split among the four EDFs, at the headline and with weaker "
           "fans (the commands below); `--edf-limits` makes every EDF's limit a constraint of the "
           "plan.",
           ("collocation-headline", "edf-weak-fans", "edf-weak-fans-limited"), edf_page,
           "the per-EDF environments (`WairHuskyEDF-*`) in MuJoCo with weaker fans"),
    Family("legs", "Legs and thrust",
           "`WairHuskyResidual-*`: policies that offset the trot's joint targets as well as "
           "thrusting.", (), None, "every figure of this family"),
    Family("feasibility", "Feasibility map",
           "`wair-feasibility` over slope x friction: where thrust is needed, where the fans "
           "suffice, where the collocation problem has a plan.",
           ("feasibility-plans",), feasibility_page,
           "the map's MuJoCo episodes (the trot alone, the plan, the MPC and policies per cell)"),
    Family("benchmarks", "Benchmarks",
           "Speed, each script printing its figure as a ratio against a reference measured in "
           "the same run:\n\n" + table(["script", "measures"], [
               ["`benchmarks/bench_vec.py`", "the vector env at several robot counts and PPO's loop "
                "against one env, and one env against bare `mj_step`"],
               ["`benchmarks/bench_cold_start.py`", "the first `make` + `reset` + `step` of a "
                "fresh process on an empty kernel cache against a warm one"],
               ["`benchmarks/bench_sim.py`", "physics steps per second of the Husky scene "
                "against Gymnasium's Ant-v5"],
               ["`benchmarks/bench_env.py`", "`WairHusky-v0` steps per second against bare "
                "`mj_step`, and a `SubprocVecEnv`"],
               ["`benchmarks/bench_step_parts.py`", "one step split into its compiled step, "
                "reward terms and Python"],
               ["`benchmarks/bench_revision.py`", "this checkout's step speed against another "
                "revision's, in turns in one run"],
               ["`benchmarks/bench_collocation.py`", "CasADi/IPOPT with exact derivatives "
                "against SciPy SLSQP with finite differences; `--body 3d`: the 3-D solve"],
               ["`benchmarks/bench_mpc.py`", "the MPC's re-solve time against its re-planning "
                "period"],
               ["`benchmarks/bench_decision_time.py`", "a policy's step (normalisation, forward "
                "pass, clipping; one torch thread) against the 3-D MPC's re-solve on "
                "`WairHusky3D-v3`, in turns in one run"],
               ["`benchmarks/bench_bc.py`", "behaviour-cloning throughput by torch thread count"],
               ["`benchmarks/bench_dagger.py`", "a policy cloned on few expert episodes against "
                "the same after DAgger rounds, and the MPC"],
               ["`benchmarks/bench_trot.py`", "one trot-controller call against the physics of "
                "its control step"],
               ["`benchmarks/bench_reset.py`", "a reset on the robust tasks (a new ramp every "
                "episode) against a nominal one, the ground moved in place against the scene "
                "compiled anew, and whole zero-action episodes both ways"],
               ["`benchmarks/bench_training.py`", "BC+PPO, BC+DAgger+PPO and PPO from scratch on "
                "the robust task: environment steps to a success line, against scratch's"],
           ]), (), None,
           "every figure of this family"),
)


def intro_text(intro: str, data: dict[str, dict[str, Any]]) -> str:
    """A family's introduction, its ``{name}`` fields filled from the headline plan's data (so
    that no number on a page is typed by hand)."""
    if "{" not in intro.replace("{doc}", ""):
        return intro
    plan = data["collocation-headline"]["outputs"]
    values = {**plan["config.json"]["collocation"], **plan["summary.json"]}
    return re.sub(r"\{([a-z_]+)\}(?!`)", lambda m: num(values[m.group(1)]), intro)


def family_page(family: Family, data: dict[str, dict[str, Any]]) -> str:
    out = [f"# {family.title}", "", intro_text(family.intro, data), ""]
    measured = family.render is not None and all(k in data for k in family.needs)
    if measured:
        out += ["## Measured for this release", ""]
        out += family.render(data)  # type: ignore[misc]
    if family.not_measured or not measured:
        what = family.not_measured if family.not_measured else "every figure of this family"
        out += ["## Not measured for this release", "",
                f"Not measured for release {release()}: {what}. Earlier figures: {HISTORY}.", ""]
    return "\n".join(out)


def release() -> str:
    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))
    import wair_gym

    return str(wair_gym.__version__)


def index_page(data: dict[str, dict[str, Any]]) -> str:
    rows = []
    for family in FAMILIES:
        records = [data[k] for k in family.needs if k in data]
        if family.render is not None and records and len(records) == len(family.needs):
            dates = sorted({r["date"][:10] for r in records})
            status = "measured " + ", ".join(dates) + (
                "; partly not measured" if family.not_measured else "")
        else:
            status = "not measured for this release"
        rows.append([f"[{family.title}]({family.key}.md)", status,
                     ", ".join(f"`{r['name']}.json`" for r in records) or "-"])
    names = [f.key for f in FAMILIES]
    return "\n".join([
        "# Results", "",
        "Every number on these pages is read from a JSON file of `docs/results/data/` when the "
        "manual is built (`docs/results/build.py`); each file was written by "
        "`docs/results/measure.py`, which ran the command it names and recorded the date, the "
        "commit, the machine and the seeds beside the command's own outputs. To measure again: "
        "`python docs/results/measure.py --list`, then `python docs/results/measure.py NAME`, "
        "then rebuild the manual and `python docs/results/build.py --readme`.", "",
        table(["family", "status", "data"], rows), "",
        f"Figures of earlier releases, not re-measured for {release()}: {HISTORY}.", "",
        "```{toctree}", ":hidden:", "", *names, "```", ""])


def headline_table(data: dict[str, dict[str, Any]]) -> str:
    """The README's table: the plan and the three controllers on the paper's scenario."""
    plan, base = data["collocation-headline"], data["baselines-headline"]
    s = plan["outputs"]["summary.json"]
    metrics = base["outputs"]["metrics.json"]
    rows = [["collocation plan (HROM, no MuJoCo)", "plan converged" if s["converged"] else "failed",
             "", num(s["min_normal_force_N"], 3), num(s["max_mu_eff"], 3),
             f"{num(s['thrust_slope_ratio_to_analytic_min'], 3)} x the static minimum"]]
    for name in base["outputs"]["config.json"]["controllers"]:
        m = metrics[name]
        n = int(m["episodes"]["count"])
        rows.append([f"MuJoCo: {CONTROLLER_NAMES[name]}", f"{round(m['success_rate']['mean'] * n)}/{n}",
                     num(m["thrust_energy"]["mean"], 3), num(m["min_normal_force_N"]["mean"], 3),
                     num(m["max_mu_eff"]["mean"], 3), ""])
    scenario = base["outputs"]["config.json"]["suite"]["scenarios"][0]
    caption = (f"{num(scenario['slope_deg'])} deg, mu {num(scenario['mu'])} (the paper's "
               f"scenario), `{base['outputs']['config.json']['env_id']}`, seeds "
               f"{seeds_text(base['seeds'])}. Measured {base['date'][:10]} at commit "
               f"`{base['commit'][:10]}` on {base['machine']['cores']} cores: "
               f"`{plan['command']}` and `{base['command']}` "
               f"(`docs/results/data/{plan['name']}.json`, `{base['name']}.json`).")
    return "\n".join([HEADLINE_START, table(
        ["on the headline ramp", "climbs", "thrust energy [N^2 s]", "min normal force [N]",
         "max mu_eff", "mean thrust on the slope"], rows), "", caption, HEADLINE_END])


def main_job_table(data: dict[str, dict[str, Any]]) -> str:
    """The README's table: the main job's comparison, over its three training seeds."""
    records = [data[k] for k in LEARNING]
    blocks = []
    for scenario in _comparison(records[0]):
        rows = learning_rows(records, scenario)
        blocks.append(table([f"{scenario}: controller", "success per seed", "mean ± std",
                             "thrust energy [N^2 s] per seed", "thrust / MPC's"], rows))
    first = records[0]
    caption = (f"`wair-pipeline --seed S`, training seeds {seeds_text([r['seeds'][0] for r in records])}; "
               f"every controller on the same seeded episodes. Measured {first['date'][:10]} at "
               f"commit `{first['commit'][:10]}` on {first['machine']['cores']} cores; the first "
               f"run (an empty kernel cache) took {num(first['wall_time_s'] / 60, 2)} min, the "
               f"others {' and '.join(num(r['wall_time_s'] / 60, 2) for r in records[1:])} min "
               f"(`docs/results/data/learning-main-seed*.json`).")
    return "\n".join([HEADLINE_START, "\n\n".join(blocks), "", caption, HEADLINE_END])


def readme_with_table(text: str, data: dict[str, dict[str, Any]]) -> str:
    start, end = text.index(HEADLINE_START), text.index(HEADLINE_END) + len(HEADLINE_END)
    measured = all(k in data for k in LEARNING)
    return text[:start] + (main_job_table(data) if measured else headline_table(data)) + text[end:]


def write_pages(out: Path) -> list[Path]:
    """Write the index and one page per family into ``out``; the paths written."""
    data = load()
    pages = {"index.md": index_page(data)}
    pages.update({f"{f.key}.md": family_page(f, data) for f in FAMILIES})
    written = []
    for name, text in pages.items():
        path = out / name
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
        written.append(path)
    return written


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--readme", action="store_true", help="rewrite the README's table")
    parser.add_argument("--check", action="store_true",
                        help="exit 1 if the README's table differs from the data's")
    args = parser.parse_args(argv)
    data = load()
    text = README.read_text()
    if args.check:
        if readme_with_table(text, data) != text:
            print("README.md's headline table is not the one of docs/results/data/: run "
                  "python docs/results/build.py --readme", file=sys.stderr)
            return 1
        return 0
    if args.readme:
        README.write_text(readme_with_table(text, data))
        return 0
    for path in write_pages(HERE):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
