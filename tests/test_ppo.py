"""PPO fine-tuning from the cloned weights: start state, TensorBoard logs, checkpoints, resume."""

from __future__ import annotations

import dataclasses
import json
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import torch as th
from _tb import accumulator, assert_steps_increase, event_files, scalar_steps
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.running_mean_std import RunningMeanStd
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from wair_gym.cli.train import build_parser, config_from_args
from wair_gym.experts.dataset import ExpertDataset
from wair_gym.runs.run_folder import (
    BC_POLICY,
    CHECKPOINT_DIR,
    CONFIG_FILE,
    FINAL_NORMALIZER,
    FINAL_POLICY,
    LATEST,
    latest_checkpoint,
    load_policy,
    policy_action,
)
from wair_gym.training.config import BCConfig, PPOConfig, TrainConfig, load_config
from wair_gym.training.pendulum_expert import PENDULUM_ID, record_pendulum_dataset
from wair_gym.training.ppo import save_model, tensorboard_key
from wair_gym.training.run import SUMMARY, TrainResult, train

ROLLOUT = 256


class ActionsAtStart(BaseCallback):
    """Records the policy's deterministic actions on fixed observations when learn() starts."""

    def __init__(self, obs: np.ndarray) -> None:
        super().__init__()
        self.obs = obs
        self.actions: np.ndarray | None = None
        self.start_timesteps: int | None = None

    def _on_training_start(self) -> None:
        normalizer = self.model.get_vec_normalize_env()
        assert normalizer is not None
        self.actions = policy_action(self.model, normalizer, self.obs)  # type: ignore[arg-type]
        self.start_timesteps = self.model.num_timesteps

    def _on_step(self) -> bool:
        return True


class WeightsAtRolloutStart(BaseCallback):
    """The policy's weights and the observation statistics at every rollout start (i.e. after
    the update before it) and at the end of training, by ``num_timesteps``; and the env steps
    this session took."""

    def __init__(self) -> None:
        super().__init__()
        self.weights: dict[int, dict[str, th.Tensor]] = {}
        self.obs_rms: dict[int, RunningMeanStd] = {}
        self.env_steps = 0

    def _record(self) -> None:
        self.weights[self.model.num_timesteps] = {
            k: v.detach().clone() for k, v in self.model.policy.state_dict().items()
        }
        normalizer = self.model.get_vec_normalize_env()
        assert normalizer is not None
        self.obs_rms[self.model.num_timesteps] = normalizer.obs_rms.copy()

    def _on_rollout_start(self) -> None:
        self._record()

    def _on_training_end(self) -> None:
        if self.model.num_timesteps not in self.weights:
            self._record()

    def _on_step(self) -> bool:
        self.env_steps += self.training_env.num_envs
        return True


class LossesOfEachUpdate:
    """The value loss SB3 records in each update, by the step count of the rollout it was
    computed from (the update runs right after that rollout, before the next one starts)."""

    def __init__(self) -> None:
        self.value_loss: dict[int, float] = {}

    @contextmanager
    def recording(self) -> Iterator[None]:
        update = PPO.train

        def recorded_update(model: PPO) -> None:
            update(model)
            self.value_loss[model.num_timesteps] = model.logger.name_to_value["train/value_loss"]

        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(PPO, "train", recorded_update)
            yield


def _same_weights(a: dict[str, th.Tensor], b: dict[str, th.Tensor]) -> bool:
    return a.keys() == b.keys() and all(th.equal(a[k], b[k]) for k in a)


def _checkpoint_weights(path: Path) -> dict[str, th.Tensor]:
    return PPO.load(path, device="cpu").policy.state_dict()


class Crash(BaseCallback):
    """Raises ``exc`` at the first step past ``after_steps`` (a run killed mid-rollout)."""

    def __init__(self, after_steps: int, exc: type[BaseException] = RuntimeError) -> None:
        super().__init__()
        self.after_steps = after_steps
        self.exc = exc

    def _on_step(self) -> bool:
        if self.model.num_timesteps > self.after_steps:
            raise self.exc("simulated interruption")
        return True


@pytest.fixture(scope="module")
def dataset() -> ExpertDataset:
    return record_pendulum_dataset(6, seed=1, action_noise_std=0.2)


@pytest.fixture(scope="module")
def experts_path(dataset: ExpertDataset, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return dataset.save(tmp_path_factory.mktemp("experts") / "pendulum.npz")


def tiny_config(run_dir: Path, experts: Path, total_timesteps: int = 2 * ROLLOUT) -> TrainConfig:
    return TrainConfig(
        env_id=PENDULUM_ID,
        experts_path=str(experts),
        out_dir=str(run_dir),
        seed=0,
        bc=BCConfig(epochs=5, batch_size=128, learning_rate=3e-3, eval_episodes=1),
        ppo=PPOConfig(
            total_timesteps=total_timesteps,
            n_envs=1,
            n_steps=ROLLOUT,
            batch_size=64,
            n_epochs=2,
            net_arch=(32, 32),
            checkpoint_every_steps=ROLLOUT,
            eval_every_steps=ROLLOUT,
            eval_episodes=1,
            progress_every_steps=0,
        ),
    )


@pytest.fixture(scope="module")
def weights() -> WeightsAtRolloutStart:
    return WeightsAtRolloutStart()


@pytest.fixture(scope="module")
def losses() -> LossesOfEachUpdate:
    return LossesOfEachUpdate()


@pytest.fixture(scope="module")
def run(
    experts_path: Path,
    dataset: ExpertDataset,
    weights: WeightsAtRolloutStart,
    losses: LossesOfEachUpdate,
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[TrainResult, ActionsAtStart]:
    probe = ActionsAtStart(dataset.observations[::50])
    threads = th.get_num_threads()
    with losses.recording():
        result = train(tiny_config(tmp_path_factory.mktemp("run") / "r", experts_path),
                       extra_callbacks=[probe, weights])
    assert th.get_num_threads() == threads  # the run's torch_threads is not left behind
    return result, probe


def test_ppo_starts_from_the_bc_policy(run: tuple[TrainResult, ActionsAtStart]) -> None:
    result, probe = run
    assert probe.actions is not None and probe.start_timesteps == 0
    bc_model, bc_norm = load_policy(result.run_dir, which="bc")
    np.testing.assert_array_equal(probe.actions, policy_action(bc_model, bc_norm, probe.obs))
    # ... and PPO then changed it.
    final_model, final_norm = load_policy(result.run_dir, which="final")
    assert not np.array_equal(probe.actions, policy_action(final_model, final_norm, probe.obs))
    # The frozen normalisation is the same before and after PPO.
    np.testing.assert_array_equal(final_norm.obs_rms.mean, bc_norm.obs_rms.mean)


def test_run_folder_contents(run: tuple[TrainResult, ActionsAtStart], experts_path: Path) -> None:
    result, _ = run
    d = Path(result.run_dir)
    for name in (CONFIG_FILE, BC_POLICY, FINAL_POLICY, FINAL_NORMALIZER, SUMMARY,
                 "bc_vecnormalize.pkl", "bc_summary.json"):
        assert (d / name).is_file(), name
    assert result.num_timesteps == 2 * ROLLOUT
    assert result.resumed_from_timesteps is None
    assert result.bc is not None and result.bc.epochs == 5
    summary = json.loads((d / SUMMARY).read_text())
    assert summary["num_timesteps"] == 2 * ROLLOUT
    assert summary["bc"]["final_val_action_mse"] == pytest.approx(result.bc.final_val_action_mse)
    assert load_config(d / CONFIG_FILE) == tiny_config(d, experts_path)
    # No temporary files are left behind by the atomic writes.
    assert not [p.name for p in d.rglob(".*")]


def test_checkpoints_hold_weights_stats_and_config(run: tuple[TrainResult, ActionsAtStart]) -> None:
    result, _ = run
    ckpt_dir = Path(result.run_dir) / CHECKPOINT_DIR
    for steps in (ROLLOUT, 2 * ROLLOUT):
        stem = f"ppo_{steps:010d}_steps"
        assert (ckpt_dir / f"{stem}.zip").is_file()
        assert (ckpt_dir / f"{stem}_vecnormalize.pkl").is_file()
        manifest = json.loads((ckpt_dir / f"{stem}.json").read_text())
        assert manifest["num_timesteps"] == steps
        assert manifest["config"]["ppo"]["n_steps"] == ROLLOUT
        assert PPO.load(ckpt_dir / f"{stem}.zip").num_timesteps == steps
    assert load_config(ckpt_dir / "config.yaml") == load_config(Path(result.run_dir) / CONFIG_FILE)
    latest = latest_checkpoint(result.run_dir)
    assert latest is not None and latest.num_timesteps == 2 * ROLLOUT
    assert result.checkpoints == ("ppo_0000000256_steps.zip", "ppo_0000000512_steps.zip")


def test_checkpoint_holds_the_weights_of_its_step_count(
    run: tuple[TrainResult, ActionsAtStart], weights: WeightsAtRolloutStart
) -> None:
    """Checkpoint N holds the policy after the update on the rollout that ended at N steps (the
    weights of the next rollout start), not the weights that collected that rollout."""
    ckpt_dir = Path(run[0].run_dir) / CHECKPOINT_DIR
    assert sorted(weights.weights) == [0, ROLLOUT, 2 * ROLLOUT]
    for steps in (ROLLOUT, 2 * ROLLOUT):
        saved = _checkpoint_weights(ckpt_dir / f"ppo_{steps:010d}_steps.zip")
        assert _same_weights(saved, weights.weights[steps]), steps
        assert not _same_weights(saved, weights.weights[steps - ROLLOUT]), steps


def _events(run_dir: str) -> list[EventAccumulator]:
    files = event_files(Path(run_dir) / "tb")
    assert files, "no TensorBoard event file"
    return [accumulator(f) for f in files]


def test_tensorboard_namespaces(
    run: tuple[TrainResult, ActionsAtStart], losses: LossesOfEachUpdate
) -> None:
    result, _ = run
    (acc,) = _events(result.run_dir)
    scalars = set(acc.Tags()["scalars"])
    for tag in ("bc/train_loss", "bc/val_loss", "bc/train_action_mse", "bc/val_action_mse",
                "bc/eval_return", "losses/value_loss", "losses/policy_gradient_loss",
                "losses/approx_kl", "charts/learning_rate", "charts/fps",
                "charts/ep_rew_mean", "eval/return", "eval/final_return"):
        assert tag in scalars, tag
    assert not [t for t in scalars if t.startswith(("train/", "rollout/", "time/"))]
    assert [e.step for e in acc.Scalars("bc/val_action_mse")] == [1, 2, 3, 4, 5]
    # Each update's values once, at the step of the rollout they were computed from.
    logged = {e.step: e.value for e in acc.Scalars("losses/value_loss")}
    assert len(acc.Scalars("losses/value_loss")) == 2
    assert logged == pytest.approx(losses.value_loss, rel=1e-6)
    text = acc.Tensors("hyperparameters/text_summary")
    table = text[0].tensor_proto.string_val[0].decode()
    assert "|ppo.n_steps|256|" in table and "|bc.loss|nll|" in table


def test_resumed_run_writes_every_step_of_a_tag_once(experts_path: Path, tmp_path: Path) -> None:
    """A crash 10 steps into the fourth rollout, two rollouts after the last checkpoint: the
    first session's events past the checkpoint are set aside, and the run's log holds every
    rollout, update and evaluation once."""
    base = tiny_config(tmp_path / "run", experts_path, total_timesteps=4 * ROLLOUT)
    config = base.replace(ppo=dataclasses.replace(base.ppo, checkpoint_every_steps=2 * ROLLOUT))
    tb = tmp_path / "run" / "tb"
    with pytest.raises(RuntimeError, match="simulated"):
        train(config, extra_callbacks=[Crash(after_steps=3 * ROLLOUT + 10)])
    ckpt = latest_checkpoint(config.out_dir)
    assert ckpt is not None and ckpt.num_timesteps == 2 * ROLLOUT
    assert scalar_steps(tb)["charts/fps"] == [ROLLOUT, 2 * ROLLOUT, 3 * ROLLOUT]

    second = WeightsAtRolloutStart()
    result = train(config.replace(resume=True), extra_callbacks=[second])
    assert result.num_timesteps == 4 * ROLLOUT and second.env_steps == 2 * ROLLOUT
    steps = assert_steps_increase(tb)
    rollouts = [ROLLOUT, 2 * ROLLOUT, 3 * ROLLOUT, 4 * ROLLOUT]
    for tag in ("charts/fps", "losses/value_loss", "losses/approx_kl", "eval/return"):
        assert steps[tag] == rollouts, tag
    assert steps["eval/final_return"] == [4 * ROLLOUT]
    assert steps["bc/val_loss"] == [1, 2, 3, 4, 5]
    # What the crashed session wrote past its checkpoint is kept aside, not lost.
    (aborted,) = tb.glob("aborted-*")
    aside = assert_steps_increase(aborted)
    assert {tag: s for tag, s in aside.items() if tag != "hyperparameters"} == {
        tag: [3 * ROLLOUT] for tag in aside if tag != "hyperparameters"
    }
    assert {"charts/fps", "losses/value_loss", "eval/return"} <= set(aside)
    # The hyperparameter table of each session, at the step it started from.
    texts = [e.step for acc in _events(str(tmp_path / "run"))
             for e in acc.Tensors("hyperparameters/text_summary")]
    assert sorted(texts) == [0, 2 * ROLLOUT]


def _scratch_config(run_dir: Path, **ppo_changes: int) -> TrainConfig:
    base = tiny_config(run_dir, Path("unused.npz"))
    return base.replace(
        experts_path=None, bc=dataclasses.replace(base.bc, epochs=0),
        ppo=dataclasses.replace(base.ppo, **ppo_changes),
    )


def _pickled_obs_rms(path: Path) -> RunningMeanStd:
    _, normalizer = load_policy(path.parent.parent, which="latest")
    return normalizer.obs_rms


def test_ppo_from_scratch_needs_no_dataset_and_keeps_running_statistics(tmp_path: Path) -> None:
    config = _scratch_config(tmp_path / "run", checkpoint_every_steps=4 * ROLLOUT)
    first = WeightsAtRolloutStart()
    with pytest.raises(KeyboardInterrupt):
        train(config, extra_callbacks=[first, Crash(after_steps=ROLLOUT + 40, exc=KeyboardInterrupt)])
    ckpt = latest_checkpoint(config.out_dir)
    assert ckpt is not None and ckpt.num_timesteps == ROLLOUT
    # The statistics in the checkpoint are those its weights were trained with, not those of
    # the 41 steps collected after them.
    saved = _pickled_obs_rms(ckpt.model_path)
    at_start = first.obs_rms[ROLLOUT]
    assert saved.count == at_start.count and first.obs_rms[0].count < at_start.count
    np.testing.assert_array_equal(saved.mean, at_start.mean)

    second = WeightsAtRolloutStart()
    result = train(config.replace(resume=True), extra_callbacks=[second])
    assert result.num_timesteps == 2 * ROLLOUT and second.env_steps == ROLLOUT
    # They continue from the checkpoint's (plus the observation of the resumed env's reset).
    assert second.obs_rms[ROLLOUT].count == at_start.count + config.ppo.n_envs
    # Still running after the resume, saved with the final policy and frozen for evaluation.
    final_model, final_norm = load_policy(config.out_dir)
    assert final_norm.training is False
    assert final_norm.obs_rms.count == second.obs_rms[2 * ROLLOUT].count > at_start.count
    assert _same_weights(final_model.policy.state_dict(), second.weights[2 * ROLLOUT])
    # Nothing about cloning is written.
    d = Path(config.out_dir)
    for name in (BC_POLICY, "bc_vecnormalize.pkl", "bc_summary.json"):
        assert not (d / name).exists(), name
    summary = json.loads((d / SUMMARY).read_text())
    assert summary["bc"] is None and summary["bc_eval"] is None
    assert summary["dataset_episode_return_mean"] is None
    assert load_config(d / CONFIG_FILE).experts_path is None
    steps = assert_steps_increase(d / "tb")
    assert not [tag for tag in steps if tag.startswith("bc/")]
    assert steps["charts/fps"] == [ROLLOUT, 2 * ROLLOUT]


def test_run_killed_before_its_first_checkpoint_restarts(tmp_path: Path) -> None:
    """Without a cloned policy to go back to, --resume starts the run again (the same seeded
    run), and the dead session's events go aside whole; without --resume it is refused."""
    config = _scratch_config(tmp_path / "run", checkpoint_every_steps=4 * ROLLOUT)
    first = WeightsAtRolloutStart()
    with pytest.raises(RuntimeError, match="simulated"):
        train(config, extra_callbacks=[first, Crash(after_steps=ROLLOUT + 10)])
    assert latest_checkpoint(config.out_dir) is None
    tb = Path(config.out_dir) / "tb"
    killed = scalar_steps(tb)
    assert killed["charts/fps"] == [ROLLOUT]
    with pytest.raises(ValueError, match="already holds a run"):
        train(config)

    second = WeightsAtRolloutStart()
    result = train(config.replace(resume=True), extra_callbacks=[second])
    assert result.resumed_from_timesteps is None and result.num_timesteps == 2 * ROLLOUT
    assert second.env_steps == 2 * ROLLOUT
    assert _same_weights(second.weights[ROLLOUT], first.weights[ROLLOUT])
    assert assert_steps_increase(tb)["charts/fps"] == [ROLLOUT, 2 * ROLLOUT]
    (aborted,) = tb.glob("aborted-*")
    assert scalar_steps(aborted) == killed
    texts = [e.step for acc in _events(config.out_dir)
             for e in acc.Tensors("hyperparameters/text_summary")]
    assert texts == [0]


def test_tensorboard_key_mapping() -> None:
    assert tensorboard_key("train/value_loss") == "losses/value_loss"
    assert tensorboard_key("train/learning_rate") == "charts/learning_rate"
    assert tensorboard_key("rollout/ep_rew_mean") == "charts/ep_rew_mean"
    assert tensorboard_key("time/fps") == "charts/fps"
    assert tensorboard_key("eval/mean_reward") == "eval/mean_reward"
    assert tensorboard_key("bc/val_loss") == "bc/val_loss"


def test_interrupted_run_resumes_from_its_last_checkpoint(experts_path: Path, tmp_path: Path) -> None:
    config = tiny_config(tmp_path / "run", experts_path)
    with pytest.raises(RuntimeError, match="simulated"):
        train(config, extra_callbacks=[Crash(after_steps=ROLLOUT)])
    ckpt = latest_checkpoint(config.out_dir)
    assert ckpt is not None and ckpt.num_timesteps == ROLLOUT
    assert not (tmp_path / "run" / FINAL_POLICY).exists()

    probe = ActionsAtStart(np.zeros((3, 3), dtype=np.float32))
    result = train(config.replace(resume=True), extra_callbacks=[probe])
    assert probe.start_timesteps == ROLLOUT
    saved = PPO.load(ckpt.model_path)
    _, normalizer = load_policy(config.out_dir, which="bc")  # same frozen stats
    np.testing.assert_array_equal(probe.actions, policy_action(saved, normalizer, probe.obs))
    assert result.resumed_from_timesteps == ROLLOUT
    assert result.num_timesteps == 2 * ROLLOUT
    assert result.bc is not None  # read back from the first session
    assert result.checkpoints == ("ppo_0000000512_steps.zip",)
    final, _ = load_policy(config.out_dir)
    assert final.num_timesteps == 2 * ROLLOUT
    # Both sessions wrote TensorBoard events; the second one continues the step axis.
    first, second = _events(config.out_dir)
    assert max(e.step for e in first.Scalars("charts/fps")) == ROLLOUT
    assert min(e.step for e in second.Scalars("charts/fps")) == 2 * ROLLOUT


def test_interruption_mid_rollout_checkpoints_the_weights_of_the_rollout_start(
    experts_path: Path, tmp_path: Path
) -> None:
    """Interrupted 40 steps into the second rollout (no checkpoint due yet): the checkpoint holds
    the weights after the first update, under their step count; the resumed run takes the
    missing steps once and ends at the configured total."""
    base = tiny_config(tmp_path / "run", experts_path)
    config = base.replace(ppo=dataclasses.replace(base.ppo, checkpoint_every_steps=4 * ROLLOUT))
    first = WeightsAtRolloutStart()
    with pytest.raises(KeyboardInterrupt):
        train(config, extra_callbacks=[first, Crash(after_steps=ROLLOUT + 40, exc=KeyboardInterrupt)])
    assert first.env_steps == ROLLOUT + 41
    ckpt = latest_checkpoint(config.out_dir)
    assert ckpt is not None and ckpt.num_timesteps == ROLLOUT
    assert ckpt.model_path.name == "ppo_0000000256_steps.zip"
    assert json.loads(ckpt.manifest_path.read_text())["num_timesteps"] == ROLLOUT
    assert PPO.load(ckpt.model_path).num_timesteps == ROLLOUT
    assert _same_weights(_checkpoint_weights(ckpt.model_path), first.weights[ROLLOUT])

    second = WeightsAtRolloutStart()
    result = train(config.replace(resume=True), extra_callbacks=[second])
    assert result.resumed_from_timesteps == ROLLOUT
    assert result.num_timesteps == config.ppo.total_timesteps == 2 * ROLLOUT
    assert second.env_steps == ROLLOUT  # the 41 steps after the checkpoint are not counted
    assert _same_weights(second.weights[ROLLOUT], first.weights[ROLLOUT])


def test_resume_below_the_checkpoint_is_refused(experts_path: Path, tmp_path: Path) -> None:
    config = tiny_config(tmp_path / "run", experts_path, total_timesteps=2 * ROLLOUT)
    train(config)
    fewer = config.replace(resume=True, ppo=dataclasses.replace(config.ppo, total_timesteps=ROLLOUT))
    with pytest.raises(ValueError, match=r"ppo\.total_timesteps must be at least the 512 steps "
                       r"of the run's last checkpoint, got 256"):
        train(fewer)


def test_existing_run_is_not_overwritten_and_resume_needs_the_same_config(
    run: tuple[TrainResult, ActionsAtStart], experts_path: Path
) -> None:
    run_dir = Path(run[0].run_dir)
    config = load_config(run_dir / CONFIG_FILE)
    with pytest.raises(ValueError, match="already holds a run"):
        train(config)
    changed = TrainConfig.from_dict(
        {**config.to_dict(), "resume": True, "seed": 4,
         "ppo": {**config.to_dict()["ppo"], "n_steps": 128}}
    )
    with pytest.raises(ValueError) as exc:
        train(changed)
    # One line naming every differing field with both values.
    assert str(exc.value).startswith(
        "resume: config differs from the run's config.yaml in "
        "ppo.n_steps (run: 256, given: 128), seed (run: 0, given: 4); only resume,"
    )
    assert "\n" not in str(exc.value)


def test_resume_accepts_the_run_folder_however_it_is_spelled(
    experts_path: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    run_dir = tmp_path / "runs" / "r"
    base = tiny_config(run_dir, experts_path, total_timesteps=ROLLOUT)
    ppo = dataclasses.replace(base.ppo, eval_every_steps=0, eval_episodes=0)
    config = base.replace(bc=dataclasses.replace(base.bc, epochs=1, eval_episodes=0), ppo=ppo)
    train(config)
    saved = (run_dir / CONFIG_FILE).read_text()
    (tmp_path / "link").symlink_to(run_dir, target_is_directory=True)
    monkeypatch.chdir(tmp_path)
    for spelled in (str(run_dir), "runs/r", "runs/r/", "./runs/r/../r", "link", str(tmp_path / "link")):
        args = build_parser().parse_args(["--out", spelled, "--resume"])
        result = train(config_from_args(args))
        assert result.run_dir == str(run_dir.resolve()), spelled
        assert result.num_timesteps == ROLLOUT and result.resumed_from_timesteps == ROLLOUT
    # The run's config still names the folder once, absolutely.
    assert load_config(run_dir / CONFIG_FILE).out_dir == str(run_dir.resolve())
    assert saved.replace("resume: false", "resume: true") == (run_dir / CONFIG_FILE).read_text()
    # A copied run folder resumes where it now is, and its config says so.
    copy = shutil.copytree(run_dir, tmp_path / "copy")
    result = train(config_from_args(build_parser().parse_args(["--out", "copy", "--resume"])))
    assert result.run_dir == str(copy.resolve())
    assert load_config(copy / CONFIG_FILE).out_dir == str(copy.resolve())


def test_finished_run_resumed_with_a_larger_budget_continues(
    experts_path: Path, tmp_path: Path
) -> None:
    config = tiny_config(tmp_path / "run", experts_path, total_timesteps=ROLLOUT)
    assert train(config).num_timesteps == ROLLOUT
    more = config.replace(
        resume=True, ppo=dataclasses.replace(config.ppo, total_timesteps=2 * ROLLOUT)
    )
    result = train(more)
    assert result.resumed_from_timesteps == ROLLOUT and result.num_timesteps == 2 * ROLLOUT
    assert load_config(Path(config.out_dir) / CONFIG_FILE).ppo.total_timesteps == 2 * ROLLOUT


def test_failed_write_keeps_the_previous_file(tmp_path: Path) -> None:
    dest = tmp_path / "policy.zip"
    dest.write_bytes(b"previous checkpoint")

    class HalfWritten:
        def save(self, path: Path) -> None:
            Path(path).write_bytes(b"partial")
            raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        save_model(HalfWritten(), dest)  # type: ignore[arg-type]
    assert dest.read_bytes() == b"previous checkpoint"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["policy.zip"]


def test_latest_manifest_naming_a_missing_file_is_an_error(tmp_path: Path) -> None:
    ckpt_dir = tmp_path / CHECKPOINT_DIR
    ckpt_dir.mkdir()
    (ckpt_dir / LATEST).write_text(json.dumps(
        {"num_timesteps": 5, "model": "gone.zip", "vecnormalize": "gone.pkl"}))
    with pytest.raises(ValueError, match="missing file"):
        latest_checkpoint(tmp_path)
    assert latest_checkpoint(tmp_path / "nothing") is None


@pytest.mark.slow
def test_ppo_fine_tuning_keeps_the_cloned_skill(tmp_path: Path) -> None:
    """20k PPO steps from the clone stay near the expert; the same budget from scratch does not
    come close (PPO alone needs on the order of 10^5 steps on Pendulum)."""
    experts = record_pendulum_dataset(20, seed=0, action_noise_std=0.2).save(tmp_path / "e.npz")
    base = tiny_config(tmp_path / "bc_ppo", experts)
    ppo = dataclasses.replace(
        base.ppo, total_timesteps=20_480, n_steps=1024, n_envs=2, batch_size=64, n_epochs=10,
        net_arch=(64, 64), checkpoint_every_steps=10_240, eval_every_steps=0, eval_episodes=10,
    )
    bc = BCConfig(epochs=60, batch_size=128, learning_rate=3e-3, eval_episodes=10)
    cloned = train(base.replace(bc=bc, ppo=ppo))
    scratch = train(base.replace(out_dir=str(tmp_path / "scratch"),
                                 bc=dataclasses.replace(bc, epochs=0), ppo=ppo))
    print(f"\nreturn: BC {cloned.bc_eval_return_mean:.1f}, BC+PPO {cloned.final_eval_return_mean:.1f}, "
          f"PPO from scratch {scratch.final_eval_return_mean:.1f}, "
          f"expert data {cloned.dataset_episode_return_mean:.1f}")
    assert cloned.final_eval_return_mean is not None and scratch.final_eval_return_mean is not None
    assert cloned.bc_eval_return_mean is not None
    assert cloned.final_eval_return_mean > cloned.bc_eval_return_mean - 50.0
    assert cloned.final_eval_return_mean > -300.0
    assert scratch.final_eval_return_mean < cloned.final_eval_return_mean - 400.0


def test_the_learning_rate_falls_linearly_to_its_final_value_across_a_resume(
    tmp_path: Path,
) -> None:
    """``learning_rate_final``: update k (after k of the run's 4 rollouts) runs at
    lr0 + k/4 (lr1 - lr0), also in the session that resumes the run after 2 of them; the
    default keeps lr0 throughout."""
    lr0, lr1 = 1e-3, 1e-4
    config = _scratch_config(tmp_path / "run", total_timesteps=4 * ROLLOUT,
                             checkpoint_every_steps=ROLLOUT)
    config = config.replace(ppo=dataclasses.replace(
        config.ppo, learning_rate=lr0, learning_rate_final=lr1))
    used: dict[int, float] = {}
    update = PPO.train

    def recorded_update(model: PPO) -> None:
        update(model)
        used[model.num_timesteps] = model.policy.optimizer.param_groups[0]["lr"]

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(PPO, "train", recorded_update)
        with pytest.raises(RuntimeError, match="simulated"):
            train(config, extra_callbacks=[Crash(after_steps=2 * ROLLOUT + 10)])
        assert sorted(used) == [ROLLOUT, 2 * ROLLOUT]
        train(config.replace(resume=True))
        expected = {k * ROLLOUT: lr0 + k / 4 * (lr1 - lr0) for k in range(1, 5)}
        assert used.keys() == expected.keys()
        for step, lr in expected.items():
            assert used[step] == pytest.approx(lr, rel=1e-12), step

        used.clear()
        constant = _scratch_config(tmp_path / "constant", total_timesteps=2 * ROLLOUT)
        train(constant)
        assert set(used.values()) == {constant.ppo.learning_rate}
