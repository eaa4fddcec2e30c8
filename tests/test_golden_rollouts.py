"""Every registered id, single and vector, gives exactly the recorded golden rollouts.

The goldens (tests/golden/) were recorded before the package was reorganised; any change of
observations, rewards, terminations or infos shows here, array by array.
"""

from __future__ import annotations

import numpy as np
import pytest
from golden.rollouts import DATA_DIR, MODES, cpu_name, golden_path, rollout

import wair_gym

CASES = [(env_id, mode) for env_id in wair_gym.ENV_IDS for mode in MODES]


@pytest.mark.parametrize(("env_id", "mode"), CASES, ids=[f"{e}-{m}" for e, m in CASES])
def test_rollout_matches_golden(env_id: str, mode: str) -> None:
    path = golden_path(env_id, mode)
    assert path.exists(), f"no golden for {env_id} {mode}: record with python -m tests.golden.rollouts --record"
    golden = dict(np.load(path))
    got = rollout(env_id, mode)
    assert sorted(got) == sorted(golden), "the rollout's keys differ from the golden's"
    recorded_on = (DATA_DIR / "CPU.txt").read_text().strip()
    for key, want in golden.items():
        assert got[key].dtype == want.dtype and got[key].shape == want.shape, key
        differ = np.flatnonzero(~((got[key] == want) | (np.isnan(got[key]) & np.isnan(want)))
                                if want.dtype.kind == "f" else got[key] != want)
        assert differ.size == 0, (
            f"{key} differs from the golden at {differ.size} entries (first flat index "
            f"{differ[0]}); goldens recorded on {recorded_on!r}, this CPU {cpu_name()!r}"
        )


def test_golden_check_sees_a_change() -> None:
    """The comparison is not vacuous: a rollout of another id differs from this one's golden."""
    a = dict(np.load(golden_path("WairHusky-v0", "single")))
    b = dict(np.load(golden_path("WairHusky-v1", "single")))
    assert np.array_equal(a["obs"], b["obs"])  # v1 changes only the reward...
    assert not np.array_equal(a["reward"], b["reward"])  # ...which the goldens do see


def test_every_env_config_hash_is_the_recorded_one() -> None:
    """Datasets, policies and cached stages are matched to their env by this hash: the
    reorganisation keeps every id's (nominal and robust task) as it was recorded."""
    import json

    import gymnasium as gym

    from wair_gym.core.config_hash import env_config_hash

    recorded = json.loads((DATA_DIR / "env_config_hashes.json").read_text())
    for env_id in wair_gym.ENV_IDS:
        for key, kwargs in ((env_id, {}), (f"{env_id}+robust", {"domain_randomization": "robust"})):
            env = gym.make(env_id, **kwargs)
            assert env_config_hash(env) == recorded[key], key
            env.close()
