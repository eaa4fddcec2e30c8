"""Which trained policy a ``wair-eval --policy`` argument names, and its name in the results.

An argument is a training run folder (its policy of ``--policy-kind``) or a file in one: the
policy or normalisation file of the final, cloned or DAgger policy, ``checkpoints/latest.json``,
or the checkpoint it names. :func:`resolve_policy` turns it into ``(run_dir, kind)``, the
arguments of :class:`wair_gym.controllers.policy.PolicyController`, which does the loading.
Each policy is named ``policy:<run>:<kind>`` in every output, ``<run>`` being the run folder's
name, with as many parent folders as it takes to tell two runs apart.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from wair_gym.training.config import POLICY_KINDS


@dataclass(frozen=True)
class PolicySpec:
    """One policy to evaluate."""

    given: str
    """The argument as given."""
    run_dir: str
    """Its training run folder (absolute)."""
    kind: str
    """Which of the run's policies (wair_gym.training.config.POLICY_KINDS)."""
    name: str = ""
    """Its name in every output (set by :func:`name_policies`)."""


def _run_files() -> dict[str, tuple[str, ...]]:
    """The files of each policy kind in a run folder, by the training pipeline's names."""
    # Imported here: the training pipeline brings torch and SB3 (seconds), which a folder
    # argument or a bad argument does not need.
    from wair_gym.training.dagger import DAGGER_NORMALIZER, DAGGER_POLICY
    from wair_gym.training.pipeline import (
        BC_NORMALIZER,
        BC_POLICY,
        FINAL_NORMALIZER,
        FINAL_POLICY,
    )

    return {"final": (FINAL_POLICY, FINAL_NORMALIZER), "bc": (BC_POLICY, BC_NORMALIZER),
            "dagger": (DAGGER_POLICY, DAGGER_NORMALIZER)}


def resolve_policy(given: str, default_kind: str) -> PolicySpec:
    """``(run_dir, kind)`` of a ``--policy`` argument (a run folder takes ``default_kind``);
    ValueError naming it when it is neither a run folder nor one of a run's policy files."""
    path = Path(given).expanduser()
    if not path.exists():
        raise ValueError(f"--policy {given!r} does not exist")
    path = path.resolve()
    if path.is_dir():
        if default_kind not in POLICY_KINDS:
            raise ValueError(
                f"--policy-kind must be one of {', '.join(POLICY_KINDS)}; got {default_kind!r}"
            )
        return PolicySpec(given, str(path), default_kind)
    from wair_gym.training.ppo import CHECKPOINT_DIR, LATEST, latest_checkpoint

    files = _run_files()
    for kind, names in files.items():
        if path.name in names:
            return PolicySpec(given, str(path.parent), kind)
    if path.parent.name == CHECKPOINT_DIR:
        run = path.parent.parent
        try:
            latest = latest_checkpoint(run)
        except ValueError as exc:
            raise ValueError(f"--policy {given!r}: {exc}") from exc
        if latest is not None and path in (
            path.parent / LATEST, latest.model_path, latest.normalizer_path,
            latest.model_path.with_suffix(".json"),
        ):
            return PolicySpec(given, str(run), "latest")
        if path.name.startswith("ppo_"):
            named = "no checkpoint" if latest is None else latest.model_path.name
            raise ValueError(
                f"--policy {given!r} is not the run's latest checkpoint ({LATEST} names "
                f"{named}); only a run's latest checkpoint can be evaluated"
            )
    allowed = sorted({n for names in files.values() for n in names})
    raise ValueError(
        f"--policy {given!r} is not a training run folder nor one of its policy files "
        f"({', '.join(allowed)}, {CHECKPOINT_DIR}/{LATEST} or the checkpoint it names)"
    )


def policy_files(spec: PolicySpec) -> tuple[str, ...]:
    """The files a policy loads from (weights, then normalisation statistics), for messages;
    the manifest when the latest checkpoint's cannot be read."""
    from wair_gym.training.ppo import CHECKPOINT_DIR, LATEST, latest_checkpoint

    run = Path(spec.run_dir)
    if spec.kind == "latest":
        try:
            latest = latest_checkpoint(run)
        except ValueError:
            latest = None
        if latest is None:
            return (str(run / CHECKPOINT_DIR / LATEST),)
        return str(latest.model_path), str(latest.normalizer_path)
    return tuple(str(run / name) for name in _run_files()[spec.kind])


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
