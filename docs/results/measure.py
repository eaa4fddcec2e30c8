"""Run one of the manual's measurements and record it as a JSON file of ``docs/results/data/``.

    python docs/results/measure.py --list
    python docs/results/measure.py collocation-headline [more names]

Each measurement is one ``wair-*`` command (run through this interpreter's installation, so the
``wair_gym`` it measures is the one this Python imports). The JSON keeps, beside the command's
own output files (verbatim), what the results pages say of every figure: the date, the commit
(and whether ``wair_gym/`` differed from it), the machine (CPU, cores, load average, Python and
the packages that decide the numbers), the command, the seeds and the wall time. Nothing else
writes these files, and :mod:`build` turns them into pages: no number on a results page is
typed by hand.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime as dt
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[2]
DATA = Path(__file__).resolve().parent / "data"

COMMANDS = {
    "wair-collocate": "wair_gym.cli.collocate",
    "wair-eval": "wair_gym.cli.evaluate",
    "wair-feasibility": "wair_gym.cli.feasibility",
    "wair-pipeline": "wair_gym.cli.pipeline",
}
"""The console scripts a measurement may run, and their modules ([project.scripts])."""

PACKAGES = ("numpy", "scipy", "mujoco", "numba", "casadi", "gymnasium",
            "stable_baselines3", "torch")


@dataclass(frozen=True)
class Measurement:
    """One command whose outputs become one data file."""

    name: str
    family: str
    """The results page it belongs to (``build.FAMILIES``)."""
    title: str
    argv: tuple[str, ...]
    """The command, ``OUT`` standing for its output folder."""
    keep: tuple[str, ...]
    """Output files (relative to OUT) kept verbatim in the data file."""
    seeds: tuple[int, ...] = ()
    """The episode seeds (empty: the command draws nothing at random)."""
    env: dict[str, str] = field(default_factory=dict)
    """Environment variables of the command; the value ``NEW_FOLDER`` is a new empty folder (an
    empty kernel cache: ``{"NUMBA_CACHE_DIR": "NEW_FOLDER"}`` measures a first run)."""


def _zoo_3d_on(name: str, title: str, env_kwargs: str) -> Measurement:
    """The zoo's robust-3d policy and the 3-D MPC on three seeded episodes of a 20 deg ramp
    with ``env_kwargs`` (JSON)."""
    return Measurement(
        name, "learning3d", title,
        ("wair-eval", "--env", "WairHusky3D-v3", "--policy", "policies/robust-3d", "--controller",
         "policy", "mpc", "--slope-deg", "20", "--mu", "0.35", "--env-kwargs", env_kwargs,
         "--episodes", "3", "--out", "OUT"),
        ("metrics.json", "config.json"),
        seeds=(0, 1, 2),
    )


MEASUREMENTS: dict[str, Measurement] = {m.name: m for m in (
    Measurement(
        "collocation-headline", "collocation",
        "The paper's scenario solved by the sagittal collocation optimiser",
        ("wair-collocate", "--no-figures", "--print-level", "0", "--out", "OUT"),
        ("summary.json", "config.json"),
    ),
    Measurement(
        "collocation-3d-headline", "3d",
        "The paper's scenario solved by the 3-D collocation optimiser",
        ("wair-collocate", "--body", "3d", "--no-figures", "--print-level", "0", "--out", "OUT"),
        ("summary.json", "config.json"),
    ),
    Measurement(
        "collocation-3d-turned20", "3d",
        "The 3-D plan on the headline ramp turned 20 deg from the walk",
        ("wair-collocate", "--body", "3d", "--ramp-yaw-deg", "20", "--no-figures",
         "--print-level", "0", "--out", "OUT"),
        ("summary.json", "config.json"),
    ),
    Measurement(
        "edf-weak-fans", "edf",
        "The headline with fans of 0.3 times the weight, planning friction 0.28, no EDF limits",
        ("wair-collocate", "--thrust-to-weight", "0.3", "--mu", "0.28", "--no-figures",
         "--print-level", "0", "--out", "OUT"),
        ("summary.json", "config.json"),
    ),
    Measurement(
        "edf-weak-fans-limited", "edf",
        "The same with every EDF's limit a constraint of the plan (--edf-limits)",
        ("wair-collocate", "--thrust-to-weight", "0.3", "--mu", "0.28", "--edf-limits",
         "--no-figures", "--print-level", "0", "--out", "OUT"),
        ("summary.json", "config.json"),
    ),
    Measurement(
        "baselines-headline", "baselines",
        "The trot alone, the open-loop plan and the MPC on the headline ramp in MuJoCo",
        ("wair-eval", "--env", "WairHusky-v1", "--suite", "headline", "--episodes", "5",
         "--controller", "none", "collocation", "mpc", "--out", "OUT"),
        ("metrics.json", "config.json"),
        seeds=tuple(range(5)),
    ),
    Measurement(
        "baselines-robust", "baselines",
        "The same controllers on seeded episodes of the robust task (friction, slope, mass, "
        "thrust gain, EDF lag, pushes and sensor noise drawn per episode, none of it told to the "
        "planners)",
        ("wair-eval", "--env", "WairHusky-v1", "--suite", "robust", "--episodes", "10",
         "--controller", "none", "collocation", "mpc", "--out", "OUT"),
        ("metrics.json", "config.json"),
        seeds=tuple(range(10)),
    ),
    Measurement(
        "baselines-sweep", "baselines",
        "The same controllers over slopes x ground friction, no randomisation",
        ("wair-eval", "--env", "WairHusky-v1", "--suite", "sweep", "--episodes", "1",
         "--controller", "none", "collocation", "mpc", "--out", "OUT"),
        ("metrics.json", "config.json"),
        seeds=(0,),
    ),
    Measurement(
        "3d-mujoco-headline", "3d",
        "The 3-D robot in MuJoCo on the headline ramp: the trot alone, the open-loop 3-D plan "
        "and the 3-D MPC",
        ("wair-eval", "--env", "WairHusky3D-v2", "--slope-deg", "30", "--mu", "0.35",
         "--episodes", "3", "--controller", "none", "collocation", "mpc", "--out", "OUT"),
        ("metrics.json", "config.json"),
        seeds=tuple(range(3)),
    ),
    *(Measurement(
        f"learning-main-seed{seed}", "learning",
        f"The main job, training seed {seed}: wair-pipeline's robust comparison" + (
            " (the first run: an empty kernel cache)" if seed == 0 else ""),
        ("wair-pipeline", "--seed", str(seed), "--out", "OUT"),
        ("comparison.json", "stages.json"),
        seeds=(seed,),
        env={"NUMBA_CACHE_DIR": "NEW_FOLDER"} if seed == 0 else {},
    ) for seed in (0, 1, 2)),
    *(Measurement(
        f"learning-3d-seed{seed}", "learning3d",
        f"Learning in 3-D, training seed {seed}: wair-pipeline's robust3d comparison",
        ("wair-pipeline", "--preset", "robust3d", "--seed", str(seed), "--out", "OUT"),
        ("comparison.json", "stages.json"),
        seeds=(seed,),
    ) for seed in range(5)),
    *(_zoo_3d_on(name, title, env_kwargs) for name, title, env_kwargs in (
        ("3d-policy-turned20", "The zoo's robust-3d policy and the 3-D MPC on a 20 deg ramp "
         "turned 20 deg from the walk (the scenario of its video)", '{"ramp_yaw_deg": 20}'),
        ("3d-policy-sideways-push", "The same on the 20 deg ramp, straight, under 25 N pushes to "
         "the side (probability 0.02 per step, 0.1 s each; the scenario of its video)",
         '{"domain_randomization": {"push_force_N": [25, 25], "push_probability": 0.02, '
         '"push_direction_deg": [90, 90]}}'),
    )),
    Measurement(
        "feasibility-plans", "feasibility",
        "Statics and collocation plans over the default slope x friction grid (no MuJoCo)",
        ("wair-feasibility", "--no-mujoco", "--quiet", "--out", "OUT"),
        ("feasibility.json",),
    ),
)}


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True,
                          check=True).stdout.strip()


def machine() -> dict[str, object]:
    """What the figures depend on besides the code."""
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    sys.path.insert(0, str(REPO))
    import wair_gym

    versions: dict[str, str | None] = {"wair-gym": wair_gym.__version__}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "cpu": cpu,
        "cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "system": f"{platform.system()} {platform.release()}",
        "python": platform.python_version(),
        "load_average_before": [round(x, 2) for x in os.getloadavg()],
        "packages": versions,
        # Where, said without this machine's paths: this checkout, or another one.
        "wair_gym_imported_from": (
            "this checkout" if Path(wair_gym.__file__).resolve().parent.parent == REPO
            else "another checkout (PYTHONPATH)"
        ),
    }


def scrub(value: Any, out: Path, name: str = "DIR") -> Any:
    """``value`` with every string's ``out`` folder written ``DIR`` (the command's own name for
    it) and paths inside this checkout relative to its top: the data files name no folder of
    the machine that measured."""
    if isinstance(value, str):
        # The command's folder is DIR; a file of this checkout is named from its top.
        return value.replace(str(out), name).replace(str(REPO) + os.sep, "")
    if isinstance(value, list):
        return [scrub(v, out, name) for v in value]
    if isinstance(value, dict):
        return {k: scrub(v, out, name) for k, v in value.items()}
    return value


def run(m: Measurement) -> Path:
    """Run ``m`` and write its data file; the path of the file."""
    with tempfile.TemporaryDirectory(prefix=f"measure-{m.name}-") as tmp:
        out = Path(tmp) / "out"
        argv = [str(out) if a == "OUT" else a for a in m.argv]
        record: dict[str, object] = {
            "name": m.name,
            "family": m.family,
            "title": m.title,
            "command": " ".join(m.argv).replace("OUT", "DIR"),
            "seeds": list(m.seeds),
            "date": dt.datetime.now(dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
            "commit": _git("rev-parse", "HEAD"),
            "code_differs_from_commit": bool(_git("status", "--porcelain", "--", "wair_gym")),
            "machine": machine(),
        }
        env = {k: (str(Path(tmp) / f"new-{k}") if v == "NEW_FOLDER" else v)
               for k, v in m.env.items()}
        for k, v in m.env.items():
            if v == "NEW_FOLDER":
                Path(env[k]).mkdir()
        record["environment"] = {k: ("a new empty folder" if v == "NEW_FOLDER" else v)
                                 for k, v in m.env.items()}
        start = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", COMMANDS[argv[0]], *argv[1:]],
                              env={**os.environ, **env}, cwd=REPO)
        record["wall_time_s"] = round(time.perf_counter() - start, 1)
        record["exit_status"] = proc.returncode
        if proc.returncode != 0:
            raise SystemExit(f"{m.name}: {' '.join(argv)} exited with {proc.returncode}")
        record["outputs"] = {name: scrub(json.loads((out / name).read_text()), out)
                             for name in m.keep}
    return _write(m, record)


def _write(m: Measurement, record: dict[str, object]) -> Path:
    DATA.mkdir(parents=True, exist_ok=True)
    path = DATA / f"{m.name}.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(record, indent=1, sort_keys=False) + "\n")
    os.replace(tmp, path)  # whole or not at all
    return path


HOW_NOT_WHAT = ("out", "workers", "verbose", "force", "baselines_from")
"""Pipeline settings that say where and how a run worked, not what it computed."""


def adopt(m: Measurement, folder: Path, commit: str) -> Path:
    """Record ``folder``, a finished run of ``m``'s ``wair-pipeline`` command made at
    ``commit`` (long runs are made once, not again for the record): refused unless its
    configuration is the command's and every stage is done with the settings the command
    gives. Its wall time is the sum of its stages' times in that folder."""
    if m.argv[0] != "wair-pipeline":
        raise SystemExit(f"--adopt takes a wair-pipeline measurement, not {m.name}")
    sys.path.insert(0, str(REPO))
    from wair_gym.cli import pipeline

    argv = [str(folder) if a == "OUT" else a for a in m.argv[1:]]
    cfg = pipeline.FLAGS.build(pipeline.build_parser().parse_args(argv))
    given = json.loads((folder / "pipeline_config.json").read_text())
    want = {k: v for k, v in dataclasses.asdict(cfg).items() if k not in HOW_NOT_WHAT}
    had = {k: v for k, v in given.items() if k not in HOW_NOT_WHAT}
    if json.loads(json.dumps(want)) != had:
        raise SystemExit(f"--adopt {folder}: its configuration is not {m.name}'s ({had} != {want})")
    records = pipeline.load_records(folder / pipeline.STAGES_FILE)
    for stage in pipeline.plan(cfg):
        rec = records.get(stage.name)
        if rec is None or rec.status != "done" or rec.hash != stage.hash:
            raise SystemExit(f"--adopt {folder}: stage {stage.name} is not done with {m.name}'s "
                             "settings")
    _git("cat-file", "-e", f"{commit}^{{commit}}")
    seconds = sum(
        (dt.datetime.fromisoformat(str(r.finished)) - dt.datetime.fromisoformat(r.started))
        .total_seconds() for r in records.values()
    )
    record: dict[str, object] = {
        "name": m.name, "family": m.family, "title": m.title,
        "command": " ".join(m.argv).replace("OUT", "DIR"), "seeds": list(m.seeds),
        "date": max(str(r.finished) for r in records.values()),
        "commit": _git("rev-parse", commit), "code_differs_from_commit": False,
        "machine": {**machine(), "load_average_before": None},
        "environment": {}, "wall_time_s": round(seconds, 1), "exit_status": 0,
        "baselines_copied": given.get("baselines_from") is not None,
        "outputs": {name: scrub(json.loads((folder / name).read_text()), folder)
                    for name in m.keep},
    }
    if given.get("baselines_from") is not None:  # the folder it copied them from: DIR0
        record["outputs"] = scrub(record["outputs"], Path(given["baselines_from"]), "DIR0")
    return _write(m, record)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("names", nargs="*", help="measurements to run (see --list)")
    parser.add_argument("--list", action="store_true", help="list the measurements")
    parser.add_argument("--adopt", type=Path, metavar="DIR",
                        help="record DIR, a finished run of the one named wair-pipeline "
                        "measurement, instead of running it")
    parser.add_argument("--commit", help="with --adopt: the commit DIR's run was made at")
    args = parser.parse_args(argv)
    if args.adopt is not None:
        if len(args.names) != 1 or args.names[0] not in MEASUREMENTS or not args.commit:
            parser.error("--adopt takes one measurement name and --commit")
        print(adopt(MEASUREMENTS[args.names[0]], args.adopt, args.commit), flush=True)
        return 0
    if args.list or not args.names:
        for m in MEASUREMENTS.values():
            print(f"{m.name:28s} {m.family:12s} {' '.join(m.argv)}")
        return 0
    unknown = sorted(set(args.names) - set(MEASUREMENTS))
    if unknown:
        parser.error(f"unknown measurements {unknown}; see --list")
    for name in args.names:
        print(f"== {name}", flush=True)
        print(run(MEASUREMENTS[name]), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
