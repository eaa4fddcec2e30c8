"""``wair-export``: a run's policy as a safe artefact, or as one ONNX or TorchScript file.

    wair-export RUN --format onnx --out policy.onnx [--policy-kind final|bc|dagger|latest]
    wair-export RUN --format torchscript --out policy.pt
    wair-export RUN --format safe --trust-pickle

The default, ``onnx``, needs onnx, onnxscript and onnxruntime, which are part of the main install
(about 33 MB of wheels beside torch's). ``onnx`` and ``torchscript`` write a single file that
maps raw float32 observations ``obs`` (N, obs_dim) to the actions the environment takes
``action`` (N, action_dim): the observation normalisation, the actor MLP, SB3's clipping of the
mean action and, for envs whose action Box is not [-1, 1], the affine map onto it are all inside,
so running it needs only onnxruntime (or torch). They are built from the run's safe artefact (:mod:`wair_gym.runs.policy_artefact`); the
export is then run on probe observations and compared with the artefact before it is kept.
Every file records the settings it was exported with (ONNX metadata, a TorchScript extra file, a
key of the artefact JSON): an existing ``--out`` is replaced only when it is this command's
export of the same run, policy and format, or with ``--overwrite``.

``safe`` writes the artefact of a run trained before artefacts existed, beside its SB3 files (or
at ``--out``). It must unpickle the SB3 zip and VecNormalize, which can run code, so it needs
``--trust-pickle``; so do ``onnx`` and ``torchscript`` for such a run. Bad flags exit with status
2 and a one-line error.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from wair_gym.cli.flags import Flags, add_flag, add_overwrite_flag, plain_help, plain_text
from wair_gym.core.field_docs import field_docs
from wair_gym.core.validation import check_choice
from wair_gym.runs.atomic import PARTIAL_MARK, atomic_write
from wair_gym.runs.output_dir import OutputDirError, OutputFile
from wair_gym.runs.run_folder import POLICY_KIND_METAVAR, check_policy_kind

if TYPE_CHECKING:
    from wair_gym.runs.policy_artefact import PolicyArtefact

FORMATS: tuple[str, ...] = ("safe", "onnx", "torchscript")
PROBE_OBSERVATIONS = 1000
"""Observations an export is checked on before it is kept."""
MAX_ACTION_DIFFERENCE = 1e-5
"""Largest action difference an export may have from the artefact on the probe observations."""
SETTINGS_KEY = "wair_export"
"""Where an export records its settings: an ONNX metadata key, a TorchScript extra file
(``extra/wair_export``) and a key of the artefact JSON."""


@dataclass(frozen=True)
class ExportConfig:
    """One export of a run's policy."""

    run_dir: str
    """Training run folder written by wair-train."""
    format: str = "onnx"
    """'onnx', 'torchscript' (one file, obs -> action) or 'safe' (the artefact, from the pickles)."""
    policy_kind: str = "final"
    """Which of the run's policies: final (after PPO), bc (cloned), dagger, latest (the last
    checkpoint) or ckpt_<steps> (the checkpoint trained on that many steps)."""
    out: str | None = None
    """File to write (needed for onnx and torchscript; safe: beside the SB3 files by default)."""
    trust_pickle: bool = False
    """Allow unpickling the run's SB3 zip and VecNormalize (they can run code); needed for safe
    and for runs without an artefact."""

    def settings(self) -> dict[str, str]:
        """What makes this export the export it is (recorded in the file it writes)."""
        return {"command": "wair-export", "run_dir": str(Path(self.run_dir).resolve()),
                "policy_kind": self.policy_kind, "format": self.format}

    def __post_init__(self) -> None:
        check_choice("--format", self.format, FORMATS)
        check_policy_kind("--policy-kind", self.policy_kind)
        if not Path(self.run_dir).is_dir():
            raise ValueError(f"RUN {self.run_dir!r} is not a folder")
        if self.format != "safe" and not self.out:
            raise ValueError(f"--format {self.format} needs --out FILE")
        if self.format == "safe" and not self.trust_pickle:
            raise ValueError("--format safe reads the run's SB3 zip and pickled VecNormalize, "
                             "which can run code when unpickled: add --trust-pickle if you trust "
                             f"{self.run_dir!r}")


def artefact_of_run(cfg: ExportConfig) -> PolicyArtefact:
    """The run's artefact: loaded, or (with trust_pickle and none on disk, or for 'safe') built
    from its SB3 files."""
    from wair_gym.core.config_hash import config_hash
    from wair_gym.runs.policy_artefact import from_sb3, load_artefact
    from wair_gym.runs.run_folder import CONFIG_FILE, load_policy, policy_files, untrusted_pickles
    from wair_gym.training.config import load_config
    from wair_gym.training.envs import env_action_space
    from wair_gym.training.run import SUMMARY

    files = policy_files(cfg.run_dir, cfg.policy_kind)
    if cfg.format != "safe" and files.artefact.is_file():
        return load_artefact(files.artefact)
    if not cfg.trust_pickle:
        raise untrusted_pickles(files)
    config_path = files.run / CONFIG_FILE
    if not config_path.is_file():
        raise FileNotFoundError(f"run config {str(config_path)!r} does not exist: the artefact "
                                "records the env id, kwargs and config hash from it")
    config = load_config(config_path)
    model, normalizer = load_policy(cfg.run_dir, which=cfg.policy_kind)
    steps = int(model.num_timesteps)
    summary = files.run / SUMMARY
    if cfg.policy_kind == "final" and summary.is_file():
        # The final policy can be an earlier evaluation's weights (ppo.keep_best).
        steps = int(json.loads(summary.read_text()).get("final_policy_steps", steps))
    elif cfg.policy_kind in ("bc", "dagger"):
        steps = 0
    return from_sb3(
        model.policy, normalizer, env_id=config.env_id, env_kwargs=config.env_kwargs,
        config_hash=config_hash(config), num_timesteps=steps,
        env_action_space=env_action_space(config.env_id, config.env_kwargs),
    )


def _weights_of(json_path: Path, why: Callable[[Path], str | None]) -> Callable[[Path], str | None]:
    """The safe format's weights beside its JSON may be replaced where the JSON may, or, with no
    JSON beside them, when they are an artefact's weights (their header says so)."""

    def weights_why(path: Path) -> str | None:
        if json_path.exists():
            return why(json_path)
        from wair_gym.runs.policy_artefact import FORMAT

        try:
            from safetensors import safe_open

            with safe_open(str(path), "pt") as f:
                written = (f.metadata() or {}).get("format")
        except Exception:  # not a safetensors file at all
            written = None
        return None if written == FORMAT else "is not a policy artefact's weights file"

    return weights_why


def probe_observations(
    artefact: PolicyArtefact, count: int = PROBE_OBSERVATIONS, seed: int = 0
) -> np.ndarray:
    """Observations spread like the training data: the normalisation's mean plus up to four of
    its standard deviations, so the normalisation's clip and the action clip are met too."""
    rng = np.random.default_rng(seed)
    std = np.sqrt(artefact.obs_var + artefact.obs_epsilon)
    return (artefact.obs_mean + 4.0 * std * rng.uniform(-1, 1, (count, artefact.obs_dim))
            ).astype(np.float32)


def export_onnx(artefact: PolicyArtefact, path: str | Path,
                settings: dict[str, str] | None = None) -> Path:
    """The artefact as one ONNX file (input ``obs``, output ``action``, batch axis dynamic),
    its env id, config hash and the export's ``settings`` in the model's metadata."""
    try:
        import onnx
        import torch as th
    except ImportError as exc:
        raise ValueError(f"--format onnx needs onnx and onnxscript, which the main install of "
                         f"wair-gym includes (reinstall it, or use --format torchscript): "
                         f"{exc}") from exc
    module = artefact.module(env_actions=True)
    example = th.as_tensor(probe_observations(artefact, 2))
    # The exporter logs every torchvision operator it skips; this model has none.
    registry_log = logging.getLogger("torch.onnx._internal.exporter._registration")
    level = registry_log.level
    registry_log.setLevel(logging.ERROR)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)  # torch's own exporter internals
            program = th.onnx.export(
                module, (example,), input_names=["obs"], output_names=["action"],
                dynamic_shapes=({0: th.export.Dim("batch")},), dynamo=True, verbose=False,
            )
    finally:
        registry_log.setLevel(level)
    model = program.model_proto
    for key, value in (("env_id", artefact.env_id), ("config_hash", artefact.config_hash),
                       ("num_timesteps", str(artefact.num_timesteps)),
                       *([(SETTINGS_KEY, json.dumps(settings, sort_keys=True))]
                         if settings else [])):
        entry = model.metadata_props.add()
        entry.key, entry.value = key, value
    onnx.checker.check_model(model)
    return atomic_write(path, lambda tmp: onnx.save_model(model, str(tmp)))


def export_torchscript(artefact: PolicyArtefact, path: str | Path,
                       settings: dict[str, str] | None = None) -> Path:
    """The artefact as one TorchScript file (``torch.jit.load(path)(obs)``), the export's
    ``settings`` in its extra file ``wair_export``."""
    import torch as th

    with warnings.catch_warnings():
        # TorchScript is deprecated upstream in favour of torch.export; it is still what
        # C++ (libtorch) deployments load.
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", FutureWarning)
        scripted = th.jit.script(artefact.module(env_actions=True))
    extra = {SETTINGS_KEY: json.dumps(settings, sort_keys=True)} if settings else {}
    return atomic_write(path, lambda tmp: scripted.save(str(tmp), _extra_files=extra))


def recorded_settings(path: Path) -> dict[str, Any] | None:
    """The settings an export recorded in ``path`` (read without running or unpickling
    anything), or None when it is no export of this command."""
    import zipfile

    text: str | None = None
    try:
        if zipfile.is_zipfile(path):  # TorchScript is a zip; its extra files are plain entries
            with zipfile.ZipFile(path) as zf:
                names = [n for n in zf.namelist() if n.endswith(f"/extra/{SETTINGS_KEY}")]
                text = zf.read(names[0]).decode() if names else None
        elif path.suffix == ".json":
            text = json.dumps(json.loads(path.read_text()).get(SETTINGS_KEY))
        else:
            import onnx

            model = onnx.load_model(str(path), load_external_data=False)
            text = next((p.value for p in model.metadata_props if p.key == SETTINGS_KEY), None)
        found = json.loads(text) if text else None
    except Exception:  # any file that does not parse as one of ours
        return None
    return found if isinstance(found, dict) else None


def recognise(cfg: ExportConfig) -> Callable[[Path], str | None]:
    """For :class:`~wair_gym.runs.output_dir.OutputFile`: None when an existing file is this
    command's export of the same settings, else why it may not be replaced."""

    def why(path: Path) -> str | None:
        found = recorded_settings(path)
        if found is None:
            return "is not a file wair-export wrote"
        if found != cfg.settings():
            return (f"was exported with other settings (the {found.get('policy_kind')} policy "
                    f"of {found.get('run_dir')!r} as {found.get('format')})")
        return None

    return why


def run_exported(path: str | Path, format: str, obs: np.ndarray) -> np.ndarray:
    """Actions of an exported file, run by onnxruntime (onnx) or torch.jit (torchscript)."""
    if format == "onnx":
        import onnxruntime as ort

        session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        return session.run(["action"], {"obs": obs})[0]
    import torch as th

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # see export_torchscript
        scripted = th.jit.load(str(path))
    with th.no_grad():
        return scripted(th.as_tensor(obs)).numpy()


def export(cfg: ExportConfig, progress: bool = True,
           artefact: PolicyArtefact | None = None) -> tuple[Path, float | None]:
    """Write the export of ``cfg`` (of ``artefact``, when the caller read it already); returns
    its path and, for onnx and torchscript, the largest action difference from the artefact on
    the probe observations."""
    from wair_gym.runs.policy_artefact import save_artefact
    from wair_gym.runs.run_folder import policy_files

    if artefact is None:
        artefact = artefact_of_run(cfg)
    if cfg.format == "safe":
        dest = Path(cfg.out) if cfg.out else policy_files(cfg.run_dir, cfg.policy_kind).artefact
        return save_artefact(artefact, dest, extra={SETTINGS_KEY: cfg.settings()}), None
    assert cfg.out is not None
    out = Path(cfg.out)
    if progress:
        print(f"wair-export: writing {cfg.format} of {cfg.policy_kind} policy to {out}",
              file=sys.stderr)
    writer = export_onnx if cfg.format == "onnx" else export_torchscript
    # Written beside the destination (named like atomic_write's temporaries, so one a killed
    # export left is removed by the next) and checked before it replaces anything.
    tmp = out.with_name(f".{out.name}{PARTIAL_MARK}unchecked{out.suffix}")
    try:
        writer(artefact, tmp, cfg.settings())
        obs = probe_observations(artefact)
        diff = float(np.max(np.abs(run_exported(tmp, cfg.format, obs) - artefact.env_action(obs))))
        if not diff <= MAX_ACTION_DIFFERENCE:
            raise ValueError(f"the {cfg.format} export differs from the artefact by {diff:.3g} "
                             f"(allowed {MAX_ACTION_DIFFERENCE:g}); not written")
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)
    return out, diff


DEFAULT_RUN = "results/train"
"""The run exported without RUN: wair-train's default --out (and wair-pipeline's training)."""

FLAGS = Flags(ExportConfig, skip=frozenset({"run_dir"}),
              choices={"format": FORMATS},
              metavars={"out": "FILE|none", "policy_kind": POLICY_KIND_METAVAR})
"""The config's flags besides the positional RUN (``policy_kind`` -> ``--policy-kind``)."""


def build_parser() -> argparse.ArgumentParser:
    docs = field_docs(ExportConfig)
    ap = argparse.ArgumentParser(prog="wair-export", description=plain_text(__doc__ or ""),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("run_dir", metavar="RUN", nargs="?", default=DEFAULT_RUN,
                    help=plain_help(docs["run_dir"]) + f" (default: {DEFAULT_RUN}, wair-train's "
                    "default --out)")
    FLAGS.add_to(ap)
    add_overwrite_flag(ap, "the --out file (or the artefact the safe format writes)")
    add_flag(ap, "--quiet", action="store_true", default=False, help="no progress lines")
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        cfg = FLAGS.build(args, run_dir=args.run_dir)
        dest = Path(cfg.out) if cfg.out else None
        if dest is None and cfg.format == "safe":
            from wair_gym.runs.run_folder import policy_files

            dest = policy_files(cfg.run_dir, cfg.policy_kind).artefact
        # The file is checked and locked, then the policy read, before anything is written
        # (a policy that cannot be read leaves no folder and no lock behind).
        why = recognise(cfg)
        weights = (((dest.with_suffix(".safetensors"), _weights_of(dest, why)),)
                   if cfg.format == "safe" else ())
        out = OutputFile(dest, "--out" if cfg.out else "the artefact", overwrite=args.overwrite,
                         recognise=why, also=weights)
        with out:
            artefact = artefact_of_run(cfg)
            path, diff = export(cfg, progress=not args.quiet, artefact=artefact)
    except (ValueError, FileNotFoundError, OutputDirError) as exc:
        print(f"wair-export: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    check = "" if diff is None else (f"; largest action difference from the artefact on "
                                     f"{PROBE_OBSERVATIONS} probe observations {diff:.3g}")
    print(f"wrote {path}{check}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
