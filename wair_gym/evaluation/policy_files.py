"""Which trained policy a ``wair-eval --policy`` argument names, and its name in the results.

An argument is a training run folder (its policy of ``--policy-kind``) or a file in one: the
policy or normalisation file of the final, cloned or DAgger policy, ``checkpoints/latest.json``
(the latest checkpoint), or a file of any checkpoint (kind ``ckpt_<steps>``). :func:`resolve_policy` turns it into ``(run_dir, kind)``, the
arguments of :class:`wair_gym.controllers.policy.PolicyController`, which does the loading.
Each policy is named ``policy:<run>:<kind>`` in every output, ``<run>`` being the run folder's
name, with as many parent folders as it takes to tell two runs apart.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from wair_gym.runs.run_folder import check_policy_kind, checkpoint_kind


@dataclass(frozen=True)
class PolicySpec:
    """One policy to evaluate."""

    given: str
    """The argument as given."""
    run_dir: str
    """Its training run folder (absolute)."""
    kind: str
    """Which of the run's policies (wair_gym.runs.run_folder.check_policy_kind)."""
    name: str = ""
    """Its name in every output (set by :func:`name_policies`)."""


def _run_files(run: Path) -> dict[str, tuple[str, ...]]:
    """The files of each policy kind in a run folder (its pickles and its safe artefact), by the
    training pipeline's names."""
    # Imported here: the training pipeline brings torch and SB3 (seconds), which a folder
    # argument or a bad argument does not need.
    from wair_gym.runs.run_folder import policy_files as run_policy_files

    out = {}
    for kind in ("final", "bc", "dagger"):
        f = run_policy_files(run, kind)
        out[kind] = (f.model.name, f.normalizer.name, f.artefact.name,
                     f.artefact.with_suffix(".safetensors").name)
    return out


def resolve_policy(given: str, default_kind: str) -> PolicySpec:
    """``(run_dir, kind)`` of a ``--policy`` argument (a run folder takes ``default_kind``);
    ValueError naming it when it is neither a run folder nor one of a run's policy files."""
    path = Path(given).expanduser()
    if not path.exists():
        raise ValueError(f"--policy {given!r} does not exist")
    path = path.resolve()
    if path.is_dir():
        return PolicySpec(given, str(path), check_policy_kind("--policy-kind", default_kind))
    from wair_gym.runs.run_folder import (
        CHECKPOINT_DIR,
        LATEST,
        artefact_path,
        checkpoint_steps_of,
        latest_checkpoint,
    )

    files = _run_files(path.parent)
    for kind, names in files.items():
        if path.name in names:
            return PolicySpec(given, str(path.parent), kind)
    if path.parent.name == CHECKPOINT_DIR:
        run = path.parent.parent
        try:
            latest = latest_checkpoint(run)
        except ValueError as exc:
            raise ValueError(f"--policy {given!r}: {exc}") from exc
        artefact = None if latest is None else artefact_path(latest.model_path)
        if latest is not None and artefact is not None and path in (
            path.parent / LATEST, latest.model_path, latest.normalizer_path,
            latest.model_path.with_suffix(".json"), artefact, artefact.with_suffix(".safetensors"),
        ):
            return PolicySpec(given, str(run), "latest")
        steps = checkpoint_steps_of(path)
        if steps is not None:
            return PolicySpec(given, str(run), checkpoint_kind(steps))
    raise ValueError(
        f"--policy {given!r} is neither a training run folder nor a policy file of one (see "
        "--help for the files it takes)"
    )


def policy_files(spec: PolicySpec, trust_pickle: bool) -> tuple[str, ...]:
    """The files a policy loads from, for messages: its safe artefact (JSON, then weights), or
    with ``trust_pickle`` its pickles (weights, then normalisation statistics); the manifest when
    the latest checkpoint's cannot be read."""
    from wair_gym.runs.run_folder import CHECKPOINT_DIR, LATEST
    from wair_gym.runs.run_folder import policy_files as run_policy_files

    try:
        f = run_policy_files(spec.run_dir, spec.kind)
    except (ValueError, FileNotFoundError):
        return (str(Path(spec.run_dir) / CHECKPOINT_DIR / LATEST),)
    if trust_pickle:
        return str(f.model), str(f.normalizer)
    return str(f.artefact), str(f.artefact.with_suffix(".safetensors"))


def name_policies(specs: list[PolicySpec]) -> list[PolicySpec]:
    """Give each policy its unique name; a policy named twice (the same run and kind, however it
    was spelt) is a ValueError."""
    seen: dict[tuple[str, str], str] = {}
    for s in specs:
        key = (s.run_dir, s.kind)
        if key in seen:
            raise ValueError(
                f"--policy names the {s.kind} policy of {s.run_dir!r} twice "
                f"({seen[key]!r} and {s.given!r})"
            )
        seen[key] = s.given
    out = []
    for s in specs:
        parts = Path(s.run_dir).parts
        depth = 1
        # Two runs in folders of the same name (a/run, b/run) are told apart by their parents.
        while depth < len(parts) and any(
            Path(o.run_dir).parts[-depth:] == parts[-depth:] and o.run_dir != s.run_dir
            for o in specs
        ):
            depth += 1
        run = "/".join(parts[-depth:])
        out.append(PolicySpec(s.given, s.run_dir, s.kind, f"policy:{run}:{s.kind}"))
    return out
