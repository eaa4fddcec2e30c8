"""The safe policy artefact: written beside every policy, the same actions as SB3, refused when
tampered with, and what wair-eval loads unless --trust-pickle."""

from __future__ import annotations

import base64
import contextlib
import json
import subprocess
import sys
import zipfile
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from _policy_run import ENV_ID, PolicyRun, copy_run, malicious_pickle

from wair_gym.cli.evaluate import main as eval_main
from wair_gym.controllers.policy import PolicyController
from wair_gym.core.config_hash import config_hash
from wair_gym.runs.policy_artefact import load_artefact, weights_path
from wair_gym.runs.run_folder import CONFIG_FILE, load_policy, policy_action, silent_logger
from wair_gym.training.config import load_config


def test_every_saved_policy_has_an_artefact(policy_run: PolicyRun) -> None:
    run = policy_run.run_dir
    assert (run / "final_policy.json").is_file() and (run / "final_policy.safetensors").is_file()
    ckpts = sorted((run / "checkpoints").glob("ppo_*_steps.zip"))
    assert [p.name for p in ckpts] == ["ppo_0000000128_steps.zip", "ppo_0000000256_steps.zip"]
    for ckpt in ckpts:
        artefact = load_artefact(ckpt.with_name(ckpt.stem + "_policy.json"), env_id=ENV_ID)
        assert artefact.num_timesteps == int(ckpt.stem.split("_")[1])
    artefact = load_artefact(run / "final_policy.json")
    config = load_config(run / CONFIG_FILE)
    assert artefact.config_hash == config_hash(config)
    assert (artefact.env_id, artefact.env_kwargs) == (config.env_id, config.env_kwargs)
    assert artefact.net_arch == config.ppo.net_arch and artefact.activation == "tanh"
    # The run's running statistics, as VecNormalize holds them.
    _, normalizer = load_policy(run)
    np.testing.assert_array_equal(artefact.obs_mean, normalizer.obs_rms.mean)
    np.testing.assert_array_equal(artefact.obs_var, normalizer.obs_rms.var)
    assert (artefact.obs_epsilon, artefact.obs_clip) == (normalizer.epsilon, normalizer.clip_obs)
    spec = json.loads((run / "final_policy.json").read_text())
    assert spec["obs_dim"] == 43 and spec["action"]["clip_low"] == [-1.0, -1.0, -1.0]


def test_artefact_acts_as_sb3_on_recorded_observations(policy_run: PolicyRun) -> None:
    obs = policy_run.observations
    model, normalizer = load_policy(policy_run.run_dir)
    reference = policy_action(model, normalizer, obs)
    artefact = load_artefact(policy_run.run_dir / "final_policy.json")
    actions = artefact.deterministic_action(obs)
    diff = float(np.max(np.abs(actions - reference)))
    print(f"\nsafe artefact vs SB3 zip + VecNormalize, {len(obs)} observations: max |diff| {diff:.3g}")
    assert diff <= 1e-5
    # SB3 clips the mean action to the Box: the scaled policy meets the clip and the interior.
    assert np.any(np.abs(reference) == 1.0) and np.any(np.abs(reference) < 0.99)
    # One observation or a batch: the same action (up to the matrix product's summation order).
    np.testing.assert_allclose(artefact.deterministic_action(obs[3]), actions[3], atol=1e-6)
    # WairHusky envs take [-1, 1]: the env action is the same.
    np.testing.assert_array_equal(artefact.env_action(obs), actions)


def test_pendulum_env_action_is_rescale_action_inverted(tmp_path: Path) -> None:
    from stable_baselines3 import PPO

    from wair_gym.runs.policy_artefact import from_sb3
    from wair_gym.runs.run_folder import to_env_action
    from wair_gym.training.envs import env_action_space, make_vec_env, running_normalizer

    venv = running_normalizer(make_vec_env("Pendulum-v1", {}, 2, "dummy"), 0.99)
    model = PPO("MlpPolicy", venv, n_steps=32, batch_size=32, n_epochs=1, seed=1,
                policy_kwargs={"net_arch": {"pi": [8], "vf": [8]}})
    model.set_logger(silent_logger())  # SB3's default logger leaves a folder in the temp dir
    model.learn(64)
    model.policy.action_net.weight.data.mul_(100.0)
    space = env_action_space("Pendulum-v1")
    artefact = from_sb3(model.policy, venv, env_id="Pendulum-v1", env_kwargs={}, config_hash="h",
                        num_timesteps=64, env_action_space=space)
    obs = np.random.default_rng(0).normal(size=(200, 3)).astype(np.float32)
    unit = policy_action(model, venv, obs)
    np.testing.assert_array_equal(artefact.deterministic_action(obs), unit)
    torque = artefact.env_action(obs)
    np.testing.assert_allclose(torque, to_env_action(unit, space), atol=1e-6)
    assert torque.max() == pytest.approx(2.0) and torque.min() == pytest.approx(-2.0)


def test_eval_metrics_equal_with_the_artefact_and_with_trusted_pickles(
    policy_run: PolicyRun, tmp_path: Path
) -> None:
    args = ["--controller", "policy", "--policy", str(policy_run.run_dir), "--slope-deg", "20",
            "--mu", "0.5", "--episodes", "2", "--seed", "3", "--quiet"]
    assert eval_main([*args, "--out", str(tmp_path / "safe")]) == 0
    assert eval_main([*args, "--trust-pickle", "--out", str(tmp_path / "trusted")]) == 0
    safe = json.loads((tmp_path / "safe" / "episodes.json").read_text())
    trusted = json.loads((tmp_path / "trusted" / "episodes.json").read_text())
    assert safe == trusted
    assert json.loads((tmp_path / "trusted" / "config.json").read_text())["trust_pickle"] is True


def _malicious_zip(original: Path, dest: Path, marker: Path) -> None:
    """The SB3 zip with one of its cloudpickled entries replaced by the marker pickle."""
    with zipfile.ZipFile(original) as src:
        files = {name: src.read(name) for name in src.namelist()}
    data = json.loads(files["data"])
    data["observation_space"][":serialized:"] = base64.b64encode(malicious_pickle(marker)).decode()
    files["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(dest, "w") as out:
        for name, blob in files.items():
            out.writestr(name, blob)


def _eval(run: Path, out: Path, *flags: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "wair_gym.cli.evaluate", "--controller", "policy",
         "--policy", str(run), "--slope-deg", "20", "--mu", "0.5", "--episodes", "1",
         "--out", str(out), "--quiet", *flags],
        capture_output=True, text=True, timeout=600,
    )


def test_malicious_pickles_in_a_run_folder_are_never_unpickled(
    policy_run: PolicyRun, tmp_path: Path
) -> None:
    run = copy_run(policy_run, tmp_path / "run")
    zip_marker, pkl_marker = tmp_path / "zip_ran", tmp_path / "pkl_ran"
    _malicious_zip(policy_run.run_dir / "final_policy.zip", run / "final_policy.zip", zip_marker)
    (run / "vecnormalize.pkl").write_bytes(malicious_pickle(pkl_marker))

    proc = _eval(run, tmp_path / "eval")
    assert proc.returncode == 0, proc.stderr
    assert not zip_marker.exists() and not pkl_marker.exists()
    assert "policy:run:final" in json.loads((tmp_path / "eval" / "metrics.json").read_text())

    # Only the pickles: refused in one line naming the missing artefact, before any episode.
    (run / "final_policy.json").unlink()
    proc = _eval(run, tmp_path / "refused")
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and str(run / "final_policy.json") in lines[0]
    assert "--trust-pickle" in lines[0] and "wair-export" in lines[0]
    assert not (tmp_path / "refused").exists()
    assert not zip_marker.exists() and not pkl_marker.exists()

    # The pickles are live: trusting them runs their code.
    proc = _eval(run, tmp_path / "trusted", "--trust-pickle")
    assert pkl_marker.exists() and proc.returncode == 2
    from stable_baselines3 import PPO

    with contextlib.suppress(Exception):  # what it does after the pickle ran does not matter
        PPO.load(run / "final_policy.zip", device="cpu")
    assert zip_marker.exists()


def _edit_json(key_path: tuple[str, ...], value: object) -> Callable[[Path], None]:
    def edit(json_path: Path) -> None:
        spec = json.loads(json_path.read_text())
        node = spec
        for key in key_path[:-1]:
            node = node[key]
        node[key_path[-1]] = value
        json_path.write_text(json.dumps(spec))

    return edit


def _flip_weights_byte(json_path: Path) -> None:
    w = weights_path(json_path)
    blob = bytearray(w.read_bytes())
    blob[-3] ^= 0xFF
    w.write_bytes(bytes(blob))


def _truncate_weights(json_path: Path) -> None:
    w = weights_path(json_path)
    w.write_bytes(w.read_bytes()[:50])


@pytest.mark.parametrize(
    ("tamper", "message"),
    [
        (lambda p: weights_path(p).write_bytes(malicious_pickle(p.parent / "ran")),
         "holds a pickle (or a zip of pickles) where a safetensors file belongs"),
        (lambda p: p.write_bytes(malicious_pickle(p.parent / "ran")),
         "holds a pickle (or a zip of pickles) where JSON belongs"),
        (_edit_json(("obs_normalization", "mean"),
                    base64.b64encode(malicious_pickle(Path("ran"))).decode()),
         "obs_normalization.mean must be a list of 43 finite numbers, got 'gAS"),
        (_edit_json(("obs_normalization", "var"), [1.0] * 42),
         "obs_normalization.var must be a list of 43 finite numbers"),
        (_flip_weights_byte, "SHA-256 differs"),
        (_truncate_weights, "is not a safetensors file"),
        (lambda p: weights_path(p).unlink(), "weights file does not exist"),
        (_edit_json(("net_arch",), [16, 8]), "tensor actor.2.weight must be finite float32 of shape (8, 16)"),
        (_edit_json(("weights", "file"), "../elsewhere.safetensors"), "must be a bare"),
        (_edit_json(("format",), "sb3-zip"), "format must be"),
        (_edit_json(("obs_normalization", "epsilon"), -1.0), "epsilon must be a positive"),
        (lambda p: p.unlink(), "does not exist"),
    ],
    ids=["pickle-weights", "pickle-json", "pickle-in-array", "short-array", "corrupt-weights",
         "truncated-weights", "missing-weights", "wrong-arch", "path-escape", "format",
         "bad-epsilon", "missing-json"],
)
def test_tampered_artefacts_are_refused_in_one_line_naming_the_file(
    policy_run: PolicyRun, tmp_path: Path, tamper: Callable[[Path], None], message: str
) -> None:
    run = copy_run(policy_run, tmp_path / "run")
    path = run / "final_policy.json"
    tamper(path)
    with pytest.raises(ValueError) as info:
        PolicyController(run)
    text = str(info.value)
    assert message in text and "\n" not in text
    assert str(path) in text or str(weights_path(path)) in text
    assert not (run / "ran").exists() and not Path("ran").exists()


def test_artefact_of_another_env_or_observation_size_is_refused(
    policy_run: PolicyRun, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = policy_run.run_dir / "final_policy.json"
    with pytest.raises(ValueError, match="trained on WairHusky-v1, not WairHusky-v0"):
        load_artefact(path, env_id="WairHusky-v0")
    with pytest.raises(ValueError, match="the policy observes 43 values, the environment gives 49"):
        load_artefact(path, obs_dim=49)
    # Through wair-eval: refused before any controller runs, naming the file.
    assert eval_main(["--controller", "none", "policy", "--policy", str(policy_run.run_dir),
                      "--env", "WairHusky-v0", "--episodes", "1", "--quiet",
                      "--out", str(tmp_path / "eval")]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "trained on WairHusky-v1, not WairHusky-v0" in err
    assert not (tmp_path / "eval").exists()
    # The trusted path checks the run's config the same way.
    with pytest.raises(ValueError, match="trained on WairHusky-v1, not WairHusky-v0"):
        PolicyController(policy_run.run_dir, trust_pickle=True, env_id="WairHusky-v0")


def test_controller_checks_the_observation_size_at_reset(policy_run: PolicyRun) -> None:
    import gymnasium as gym

    controller = PolicyController(policy_run.run_dir, which="latest")
    assert controller.artefact is not None and controller.artefact.num_timesteps == 256
    other = SimpleNamespace(observation_space=gym.spaces.Box(-1.0, 1.0, (40,)))
    with pytest.raises(ValueError, match=r"policy observes \(43,\), the environment gives \(40,\)"):
        controller.reset(other)  # type: ignore[arg-type]
