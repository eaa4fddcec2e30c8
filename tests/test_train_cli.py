"""``wair-train`` end to end in a subprocess, and the refusal of bad flags and config values."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from contextlib import nullcontext
from importlib.metadata import entry_points
from pathlib import Path

import numpy as np
import pytest
import yaml
from _tb import assert_steps_increase, scalar_steps

from wair_gym.cli.train import build_parser, config_from_args, main
from wair_gym.core.field_docs import field_docs
from wair_gym.experts.dataset import ExpertDataset
from wair_gym.runs.run_folder import load_policy
from wair_gym.training.config import (
    BCConfig,
    PPOConfig,
    TrainConfig,
    load_config,
    save_config,
)
from wair_gym.training.envs import observation_stats
from wair_gym.training.pendulum_expert import PENDULUM_ID, record_pendulum_dataset

TINY = [
    "--env", PENDULUM_ID, "--seed", "3", "--bc-epochs", "3", "--bc-eval-episodes", "1",
    "--ppo-timesteps", "128", "--ppo-n-envs", "1", "--ppo-n-steps", "64", "--ppo-batch-size", "32",
    "--ppo-n-epochs", "1", "--ppo-net-arch", "16", "16", "--ppo-checkpoint-every-steps", "64",
    "--ppo-eval-every-steps", "0", "--ppo-eval-episodes", "1", "--ppo-progress-every-steps", "64",
]


@pytest.fixture(scope="module")
def experts_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    ds = record_pendulum_dataset(4, seed=2, action_noise_std=0.2)
    return ds.save(tmp_path_factory.mktemp("experts") / "pendulum.npz")


def test_cli_runs_end_to_end_in_a_subprocess(experts_path: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-m", "wair_gym.cli.train", "--experts", str(experts_path),
         "--out", str(out), *TINY],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    for name in ("config.yaml", "bc_policy.zip", "final_policy.zip", "vecnormalize.pkl",
                 "train_summary.json", "bc_policy.json", "bc_policy.safetensors",
                 "final_policy.json", "final_policy.safetensors"):
        assert (out / name).is_file(), name
    ckpts = list((out / "checkpoints").glob("ppo_*_steps.zip"))
    assert ckpts and all(p.with_name(p.stem + "_policy.safetensors").is_file() for p in ckpts)
    assert list((out / "tb").glob("events.out.tfevents.*"))
    summary = json.loads((out / "train_summary.json").read_text())
    assert summary["num_timesteps"] == 128
    config = load_config(out / "config.yaml")
    assert (config.seed, config.bc.epochs, config.ppo.net_arch) == (3, 3, (16, 16))
    assert "BC val action MSE" in proc.stdout
    assert "ppo 64/128 steps" in proc.stderr  # the progress line (logging writes to stderr)


# A run that would go on for hours: it is stopped by the signal under test. Rollouts of 8 x 32 steps.
ROLL = 256
LONG_RUN = [
    "--env", PENDULUM_ID, "--seed", "5", "--bc-epochs", "1", "--bc-eval-episodes", "0",
    "--ppo-timesteps", "100000000", "--ppo-n-envs", "8", "--ppo-n-steps", "32",
    "--ppo-batch-size", "64", "--ppo-n-epochs", "1", "--ppo-net-arch", "16", "16",
    "--ppo-checkpoint-every-steps", "512", "--ppo-eval-every-steps", "512",
    "--ppo-eval-episodes", "1", "--ppo-progress-every-steps", "0",
]


def _start_training(experts: Path, out: Path, *flags: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "wair_gym.cli.train", "--experts", str(experts), "--out", str(out),
         *LONG_RUN, *flags],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def _wait_until(done: Callable[[], bool], proc: subprocess.Popen[str], what: str) -> None:
    """Wait until the run got as far as ``done`` says; fail if the process ends first."""
    deadline = time.monotonic() + 120.0  # only so that a broken run cannot hang the tests
    while not done():
        if proc.poll() is not None:
            pytest.fail(f"wair-train ended with {proc.returncode} first: {proc.communicate()[1]}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail(f"{what} did not happen")
        time.sleep(0.05)


def _wait_for(path: Path, proc: subprocess.Popen[str]) -> None:
    _wait_until(path.exists, proc, f"{path} appearing")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_stops_with_a_checkpoint_and_resume_ends_at_the_total(
    sig: signal.Signals, experts_path: Path, tmp_path: Path
) -> None:
    out = tmp_path / "run"
    proc = _start_training(experts_path, out)
    _wait_for(out / "checkpoints" / "latest.json", proc)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 128 + sig, err
    assert f"interrupted by {sig.name}; the last checkpoint is at" in err
    assert not (out / "final_policy.zip").exists() and not (out / "train_summary.json").exists()
    manifest = json.loads((out / "checkpoints" / "latest.json").read_text())
    stopped_at = manifest["num_timesteps"]
    # The weights' step count: a whole number of rollouts, the last one's update included.
    assert stopped_at >= 512 and stopped_at % ROLL == 0
    assert manifest["model"] == f"ppo_{stopped_at:010d}_steps.zip"

    total = stopped_at + 2 * ROLL
    assert main(["--out", str(out), "--resume", "--ppo-timesteps", str(total)]) == 0
    summary = json.loads((out / "train_summary.json").read_text())
    assert summary["resumed_from_timesteps"] == stopped_at
    assert summary["num_timesteps"] == total
    # Every rollout of the run is in the TensorBoard log once, whichever session collected it,
    # and so is the update on it.
    steps = assert_steps_increase(out / "tb")
    rollouts = list(range(ROLL, total + 1, ROLL))
    assert steps["charts/fps"] == steps["losses/value_loss"] == rollouts


def test_a_run_resumed_from_a_checkpoint_falls_back_to_its_cloned_policy(
    experts_path: Path, tmp_path: Path
) -> None:
    """keep_best's fallback in a resumed run is the policy saved before PPO, not the weights of
    the checkpoint the run resumed from."""
    import torch
    from stable_baselines3 import PPO

    from wair_gym.runs.run_folder import latest_checkpoint, load_normalizer
    from wair_gym.training.run import start_weights

    out = tmp_path / "run"
    assert main(["--experts", str(experts_path), "--out", str(out), *TINY]) == 0
    ckpt = latest_checkpoint(out)
    assert ckpt is not None and ckpt.num_timesteps == 128
    resumed = PPO.load(ckpt.model_path, device="cpu")
    normalizer = load_normalizer(ckpt.normalizer_path, None)
    cloned = PPO.load(out / "bc_policy.zip", device="cpu").policy.state_dict()
    weights, _ = start_weights(out, resumed, normalizer, True, None)
    assert weights.keys() == cloned.keys()
    assert all(torch.equal(weights[k], cloned[k]) for k in cloned)
    # PPO changed the weights, so the checkpoint's are not the cloned ones.
    assert not all(torch.equal(v, cloned[k]) for k, v in resumed.policy.state_dict().items())
    own, _ = start_weights(out, resumed, normalizer, False, None)
    assert all(torch.equal(own[k], v) for k, v in resumed.policy.state_dict().items())


def test_a_resumed_run_still_chooses_among_the_best_evaluations_before_its_checkpoint(
    experts_path: Path, tmp_path: Path
) -> None:
    """keep_best after a resume: the best evaluation of an earlier session up to the checkpoint
    the run resumed from stays a candidate, one after it (of weights the resumed run trains
    again) is set aside. The candidates are planted so that the choice is known: the weights of
    the checkpoint at 64 steps with a return no evaluation can reach, and a better one at 192."""
    import torch
    from stable_baselines3 import PPO

    from wair_gym.runs.run_folder import checkpoint_files, load_normalizer
    from wair_gym.training.candidates import CANDIDATES_DIR, save_candidate

    out = tmp_path / "run"
    assert main(["--experts", str(experts_path), "--out", str(out), *TINY]) == 0
    candidates = out / CANDIDATES_DIR
    for real in candidates.glob("best_*.pt"):
        real.unlink()
    model_64, norm_64, _ = checkpoint_files(out, 64)
    weights_64 = PPO.load(model_64, device="cpu").policy.state_dict()
    obs_rms_64 = load_normalizer(norm_64, None).obs_rms
    save_candidate(candidates, 64, {"return": 1e9}, weights_64, obs_rms_64)
    save_candidate(candidates, 192, {"return": 2e9}, weights_64, obs_rms_64)

    assert main(["--out", str(out), "--resume", "--ppo-timesteps", "256"]) == 0
    summary = json.loads((out / "train_summary.json").read_text())
    assert (summary["resumed_from_timesteps"], summary["num_timesteps"]) == (128, 256)
    assert summary["final_policy_steps"] == 64
    final = PPO.load(out / "final_policy.zip", device="cpu").policy.state_dict()
    assert all(torch.equal(final[k], v) for k, v in weights_64.items())
    (aside,) = candidates.glob("aborted-*")
    assert [p.name for p in aside.iterdir()] == ["best_0000000192.pt"]


def test_run_killed_before_its_first_checkpoint_resumes_from_its_cloned_policy(
    experts_path: Path, tmp_path: Path
) -> None:
    """SIGKILL (nothing can be saved) after some PPO rollouts but before any checkpoint: --resume
    restarts PPO from the cloned policy, and the killed session's PPO events are set aside."""
    out = tmp_path / "run"
    proc = _start_training(experts_path, out, "--ppo-checkpoint-every-steps", "100000000")
    _wait_until(lambda: len(scalar_steps(out / "tb").get("charts/fps", [])) >= 2, proc,
                "two PPO rollouts")
    proc.kill()
    proc.communicate(timeout=60)
    assert not (out / "checkpoints").exists() and (out / "bc_policy.zip").is_file()

    assert main(["--out", str(out), "--resume", "--ppo-timesteps", str(2 * ROLL)]) == 0
    summary = json.loads((out / "train_summary.json").read_text())
    assert (summary["resumed_from_timesteps"], summary["num_timesteps"]) == (0, 2 * ROLL)
    steps = assert_steps_increase(out / "tb")
    assert steps["charts/fps"] == steps["losses/value_loss"] == [ROLL, 2 * ROLL]
    assert steps["bc/val_loss"] == [1]  # the cloning the run resumed from
    (aborted,) = (out / "tb").glob("aborted-*")
    aside = scalar_steps(aborted)
    assert aside["charts/fps"][:2] == [ROLL, 2 * ROLL]
    assert not [tag for tag in aside if tag.startswith("bc/")]


def test_console_script_is_declared() -> None:
    (ep,) = [e for e in entry_points(group="console_scripts") if e.name == "wair-train"]
    assert ep.value == "wair_gym.cli.train:main"


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--bc-epochs", "-1"], "--bc-epochs must be an integer in [0, 1000000], got -1"),
        (["--ppo-timesteps", "-5"], "--ppo-timesteps must be an integer in [0,"),
        (["--bc-val-fraction", "1.5"], "--bc-val-fraction must be in (0, 0.9], got 1.5"),
        (["--bc-learning-rate", "0"], "--bc-learning-rate must be in (0, 1]"),
        (["--bc-loss", "huber"], "--bc-loss must be one of 'nll', 'mse'; got 'huber'"),
        (["--ppo-vec-env", "threads"], "--ppo-vec-env must be one of 'batched', 'dummy', 'subproc'"),
        (["--ppo-net-arch", "64", "0"], "--ppo-net-arch[1] must be an integer in [1, 4096], got 0"),
        (["--ppo-n-envs", "0"], "--ppo-n-envs must be an integer in [1, 512], got 0"),
        (["--ppo-gamma", "1.2"], "--ppo-gamma must be in [0, 1], got 1.2"),
        (["--seed", "-1"], "--seed must be an integer in [0, 2147483647], got -1"),
        (["--env-kwargs", "{slope"], "--env-kwargs must be a JSON object"),
        (["--env-kwargs", "[1, 2]"], "--env-kwargs must be a mapping"),
        (["--ppo-n-envs", "1", "--ppo-n-steps", "64", "--ppo-batch-size", "512"],
         "ppo.batch_size must be in [2, ppo.n_steps * ppo.n_envs = 64], got 512"),
        (["--bc-epochs", "many"], "argument --bc-epochs: invalid int value: 'many'"),
        (["--experts", "none"], "experts_path must name an expert dataset when bc.epochs > 0 "
                                "(got None with bc.epochs = 50)"),
    ],
)
def test_bad_flags_are_refused_naming_the_flag(
    flags: list[str], message: str, experts_path: Path, tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as exc:
        main(["--experts", str(experts_path), "--out", str(out), *flags])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert not out.exists()  # refused before any work


def test_missing_experts_file_is_refused_before_work(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert main(["--experts", str(tmp_path / "none.npz"), "--out", str(out), *TINY]) == 2
    assert "experts_path" in capsys.readouterr().err
    assert not out.exists()


def test_dataset_of_another_env_is_refused(experts_path: Path, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    flags = [*TINY, "--env", "MountainCarContinuous-v0"]
    assert main(["--experts", str(experts_path), "--out", str(out), *flags]) == 2
    assert "dataset" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: BCConfig(epochs=-2), "bc.epochs must be an integer in [0, 1000000], got -2"),
        (lambda: BCConfig(epochs=2.5), "bc.epochs must be an integer, got 2.5"),
        (lambda: BCConfig(pretrain_value="yes"), "bc.pretrain_value must be true or false"),
        (lambda: BCConfig(final_log_std=5.0), "bc.final_log_std must be in [-20, 2], got 5.0"),
        (lambda: BCConfig(obs_std_min=0.0), "bc.obs_std_min must be in (0, inf)"),
        (lambda: PPOConfig(clip_range=-0.1), "ppo.clip_range must be in (0, 10]"),
        (lambda: PPOConfig(checkpoint_every_steps=0), "ppo.checkpoint_every_steps must be"),
        (lambda: PPOConfig(net_arch=()), "ppo.net_arch must have between 1 and 8 layers"),
        (lambda: PPOConfig(device="tpu"), "ppo.device must be one of"),
        (lambda: TrainConfig(seed=True), "seed must be an integer, got True"),
        (lambda: TrainConfig(env_id=""), "env_id must be a non-empty string"),
        (lambda: TrainConfig.from_dict({"bc": {"epoch": 3}}), "unknown config field(s) bc.epoch"),
        (lambda: TrainConfig.from_dict({"lr": 3}), "unknown config field(s) lr"),
        (lambda: TrainConfig(experts_path=None, bc=BCConfig(epochs=2)),
         "experts_path must name an expert dataset when bc.epochs > 0 (got None with bc.epochs = 2)"),
        (lambda: TrainConfig(experts_path=" "), "experts_path must be a non-empty string"),
    ],
)
def test_bad_config_values_are_refused_naming_the_field(make: Callable[[], object], message: str) -> None:
    with pytest.raises(ValueError) as exc:
        make()
    assert message in str(exc.value)


def test_config_yaml_round_trip_and_flag_precedence(tmp_path: Path) -> None:
    config = TrainConfig(
        env_id=PENDULUM_ID, env_kwargs={"g": 9.81}, seed=7,
        bc=BCConfig(epochs=11, loss="mse", final_log_std=None),
        ppo=PPOConfig(net_arch=(8, 4), n_steps=32, batch_size=16),
    )
    path = save_config(config, tmp_path / "c.yaml")
    assert load_config(path) == config
    assert yaml.safe_load(path.read_text())["ppo"]["net_arch"] == [8, 4]
    args = build_parser().parse_args(["--config", str(path), "--bc-epochs", "4", "--seed", "1"])
    merged = config_from_args(args)
    assert merged == TrainConfig.from_dict(
        {**config.to_dict(), "seed": 1, "bc": {**config.to_dict()["bc"], "epochs": 4}}
    )
    bad = tmp_path / "bad.yaml"
    bad.write_text("bc:\n  epochs: -3\n")
    with pytest.raises(ValueError, match=r"bc\.epochs must be an integer in \[0"):
        load_config(bad)


def test_config_paths_are_absolute_wherever_the_config_is_read(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    (tmp_path / "work" / "data").mkdir(parents=True)
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "alias").symlink_to(tmp_path / "work", target_is_directory=True)
    monkeypatch.chdir(tmp_path / "work")
    config = TrainConfig(experts_path="data/e.npz", out_dir="../alias/runs/./x/")
    work = (tmp_path / "work").resolve()
    assert config.experts_path == str(work / "data" / "e.npz")
    assert config.out_dir == str(work / "runs" / "x")  # the symlink followed
    path = save_config(config, tmp_path / "elsewhere" / "c.yaml")
    assert yaml.safe_load(path.read_text())["out_dir"] == str(work / "runs" / "x")
    monkeypatch.chdir(tmp_path / "elsewhere")
    assert load_config("c.yaml") == config
    args = build_parser().parse_args(["--out", "run", "--experts", "../work/data/e.npz"])
    from_flags = config_from_args(args)
    assert from_flags.out_dir == str(tmp_path.resolve() / "elsewhere" / "run")
    assert from_flags.experts_path == config.experts_path


def test_without_cloning_no_dataset_is_needed_unless_one_is_named(tmp_path: Path) -> None:
    def parsed(*flags: str) -> TrainConfig:
        return config_from_args(build_parser().parse_args(list(flags)))

    default = str(Path(TrainConfig.experts_path).resolve())
    assert parsed().experts_path == default  # cloning runs keep the default dataset
    assert parsed("--bc-epochs", "0").experts_path is None
    assert parsed("--bc-epochs", "0", "--experts", "d.npz").experts_path == str(Path("d.npz").resolve())
    assert parsed("--bc-epochs", "0", "--experts", "none").experts_path is None
    named = save_config(TrainConfig(experts_path="e.npz", bc=BCConfig(epochs=0)), tmp_path / "n.yaml")
    assert parsed("--config", str(named)).experts_path == str(Path("e.npz").resolve())
    unnamed = tmp_path / "u.yaml"
    unnamed.write_text("bc:\n  epochs: 0\n")
    assert parsed("--config", str(unnamed)).experts_path is None


@pytest.mark.parametrize("with_dataset", [False, True], ids=["no dataset", "dataset"])
def test_ppo_from_scratch_writes_nothing_about_cloning(
    with_dataset: bool, experts_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    flags = [*TINY, "--bc-epochs", "0", "--out", str(out)]
    assert main([*flags, *(["--experts", str(experts_path)] if with_dataset else [])]) == 0
    assert "BC" not in capsys.readouterr().out
    for name in ("bc_policy.zip", "bc_vecnormalize.pkl", "bc_summary.json"):
        assert not (out / name).exists(), name
    summary = json.loads((out / "train_summary.json").read_text())
    assert summary["bc"] is None and summary["num_timesteps"] == 128
    assert (summary["dataset_episode_return_mean"] is not None) == with_dataset
    assert not [tag for tag in assert_steps_increase(out / "tb") if tag.startswith("bc/")]
    _, normalizer = load_policy(out)
    if with_dataset:  # the dataset's frozen statistics, as a cloned run would use
        ds = ExpertDataset.load(experts_path)
        expected = observation_stats(ds.observations, BCConfig().obs_std_min)
        np.testing.assert_allclose(normalizer.obs_rms.mean, expected.mean)
        assert normalizer.obs_rms.count == len(ds.observations)
    else:  # running statistics of every observation collected: 128 steps' and two resets',
        # the start's and that of the new episodes at the checkpoint of 64 steps (a restart
        # point, training.ppo)
        assert normalizer.obs_rms.count == pytest.approx(2 + 128, abs=1e-3)


def test_resume_reuses_the_runs_own_config(tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    saved = TrainConfig(env_id=PENDULUM_ID, out_dir=str(run), bc=BCConfig(epochs=9))
    save_config(saved, run / "config.yaml")
    args = build_parser().parse_args(["--out", str(run), "--resume", "--ppo-timesteps", "999"])
    resumed = config_from_args(args)
    assert resumed.resume and resumed.bc.epochs == 9 and resumed.env_id == PENDULUM_ID
    assert resumed.ppo.total_timesteps == 999


def test_help_lists_every_field_with_its_docstring(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    for cls, prefix in ((BCConfig, "--bc-"), (PPOConfig, "--ppo-")):
        for name, doc in field_docs(cls).items():
            assert doc.split("(")[0].strip()[:30] in text, name
            if (prefix, name) != ("--ppo-", "total_timesteps"):
                assert prefix + name.replace("_", "-") in text
    assert "--ppo-timesteps" in text and "--bc-epochs" in text


def test_cuda_without_a_cuda_device_is_refused(
    experts_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has a CUDA device")
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as exc:
        main(["--experts", str(experts_path), "--out", str(out), "--ppo-device", "cuda"])
    assert exc.value.code == 2
    assert "'cuda' but this torch sees no CUDA device" in capsys.readouterr().err
    assert not out.exists()


def test_ppo_starts_from_another_runs_final_policy(experts_path: Path, tmp_path: Path) -> None:
    """--init-policy: the run's starting policy is the other run's final one, actor and critic
    and observation statistics, without cloning; with 0 PPO steps it is the final policy too."""
    import torch
    from stable_baselines3 import PPO

    from wair_gym.runs.run_folder import load_normalizer

    first = tmp_path / "first"
    assert main(["--experts", str(experts_path), "--out", str(first), *TINY]) == 0
    second = tmp_path / "second"
    assert main(["--env", PENDULUM_ID, "--init-policy", str(first), "--out", str(second),
                 "--seed", "4", "--ppo-timesteps", "0", "--ppo-n-envs", "1", "--ppo-n-steps", "64",
                 "--ppo-batch-size", "32", "--ppo-net-arch", "16", "16",
                 "--ppo-eval-episodes", "1"]) == 0
    config = load_config(second / "config.yaml")
    assert (config.init_policy, config.bc.epochs, config.experts_path) == (str(first), 0, None)
    assert not (second / "bc_policy.zip").exists()
    before = PPO.load(first / "final_policy.zip", device="cpu").policy.state_dict()
    after = PPO.load(second / "final_policy.zip", device="cpu").policy.state_dict()
    assert before.keys() == after.keys()
    assert all(torch.equal(before[k], after[k]) for k in before)  # the critic's too
    stats = (load_normalizer(p, None).obs_rms for p in (first / "vecnormalize.pkl",
                                                        second / "vecnormalize.pkl"))
    a, b = stats
    np.testing.assert_array_equal(a.mean, b.mean)
    np.testing.assert_allclose(a.var, b.var, rtol=1e-6)  # the artefact stores them as float64
    # Resumed from a checkpoint, keep_best falls back to that same policy.
    from wair_gym.training.run import start_weights

    fallback, fallback_rms = start_weights(second, PPO.load(first / "bc_policy.zip"), b, True,
                                           None, config)
    assert all(torch.equal(before[k], fallback[k]) for k in before)
    np.testing.assert_array_equal(fallback_rms.mean, a.mean)


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--ppo-net-arch", "32"], "has the network [16, 16] tanh, this run's is [32] tanh"),
        (["--bc-epochs", "2", "--experts", "EXPERTS"], "needs bc.epochs 0, dagger.rounds 0"),
        (["--env", "MountainCarContinuous-v0"], "was trained on Pendulum-v1"),
    ],
)
def test_an_init_policy_that_does_not_fit_is_refused_before_any_work(
    flags: list[str], message: str, experts_path: Path, tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    first = tmp_path / "first"
    assert main(["--experts", str(experts_path), "--out", str(first), *TINY]) == 0
    flags = [str(experts_path) if f == "EXPERTS" else f for f in flags]
    out = tmp_path / "second"
    base = ["--env", PENDULUM_ID, "--ppo-net-arch", "16", "16"]
    with pytest.raises(SystemExit) if "--bc-epochs" in flags else nullcontext():
        rc = main([*base, "--init-policy", str(first), "--out", str(out), *flags])
        assert rc == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) >= 1 and message in err[-1]
    assert not out.exists()


def test_an_init_policy_folder_without_a_final_policy_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "unfinished").mkdir()
    out = tmp_path / "run"
    assert main(["--env", PENDULUM_ID, "--init-policy", str(tmp_path / "unfinished"),
                 "--out", str(out)]) == 2
    assert "is not a finished run folder (no final_policy.zip, final_policy.json)" in (
        capsys.readouterr().err)
    assert not out.exists()
