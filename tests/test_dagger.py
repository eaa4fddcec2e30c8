"""DAgger between BC and PPO: the expert labels the states the policy visits, the aggregate grows
by exactly those states, agreement is measured right, resume skips finished rounds, and the
command line runs it and refuses bad values.

Episodes are 20 steps (0.4 s) on a 10 degree slope; the unit tests label with a deterministic
stand-in expert in this process, the command-line test with the MPC in worker processes.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecNormalize

from wair_gym.cli.train import build_parser, config_from_args, main
from wair_gym.controllers.base import Controller
from wair_gym.controllers.mpc import MPCController
from wair_gym.controllers.policy import PolicyController
from wair_gym.core.field_docs import field_docs
from wair_gym.envs.wair_husky import WairHuskyEnv
from wair_gym.experts.dataset import ExpertDataset
from wair_gym.experts.generate import ExpertGenConfig, generate
from wair_gym.runs.run_folder import DAGGER_POLICY, load_policy, policy_action
from wair_gym.training.config import (
    BCConfig,
    DAggerConfig,
    PPOConfig,
    TrainConfig,
    config_differences,
    load_config,
    save_config,
)
from wair_gym.training.dagger import (
    DAGGER_DATASET,
    DAGGER_SUMMARY,
    DAggerResult,
    LearnerWithExpertMixture,
    action_agreement,
    collect_round,
    round_policy_path,
    round_specs,
    run_dagger,
)
from wair_gym.training.envs import frozen_normalizer, make_vec_env, observation_stats
from wair_gym.training.ppo import build_ppo

ENV_ID = "WairHusky-v1"
ENV_KWARGS = {"slope_deg": 10.0, "max_episode_steps": 20}
PPO_TINY = PPOConfig(n_envs=1, n_steps=64, batch_size=64, net_arch=(16, 16), vec_env="dummy")


def fake_label(obs: np.ndarray) -> np.ndarray:
    """The stand-in expert's action: a fixed function of the observation, so a test can recompute
    it at any recorded state (and it differs from what an untrained policy does)."""
    return np.clip(0.5 * np.asarray(obs)[[0, 2, 4]] + 0.2, -1.0, 1.0).astype(np.float32)


@dataclass
class ObsExpert:
    """Deterministic stand-in for the MPC; counts its act() calls."""

    name: str = "fake"
    calls: int = 0

    def reset(self, env: WairHuskyEnv) -> None:
        pass

    def act(self, obs: np.ndarray, env: WairHuskyEnv) -> np.ndarray:
        self.calls += 1
        return fake_label(obs)


class SimulatedCrashError(Exception):
    pass


@dataclass
class ExpertFactory:
    """Makes ObsExperts, remembers them, and raises once ``fail_at`` experts were made."""

    fail_at: int | None = None
    made: list[ObsExpert] = field(default_factory=list)

    def __call__(self) -> Controller:
        if self.fail_at is not None and len(self.made) >= self.fail_at:
            raise SimulatedCrashError
        self.made.append(ObsExpert())
        return self.made[-1]


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread() -> Iterator[None]:
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


@pytest.fixture(scope="module")
def experts(tmp_path_factory: pytest.TempPathFactory) -> tuple[ExpertDataset, Path]:
    path = tmp_path_factory.mktemp("experts") / "experts.npz"
    cfg = ExpertGenConfig(
        out=str(path), env_kwargs=ENV_KWARGS, episodes=2, experts=("collocation",),
        slope_deg_range=(10.0, 10.0), mu_range=(0.35, 0.35), workers=1,
    )
    return generate(cfg, progress=False), path


def train_config(experts_path: Path, out: Path, **dagger: object) -> TrainConfig:
    settings = {"rounds": 2, "episodes_per_round": 2, "epochs": 1, "workers": 1, **dagger}
    return TrainConfig(
        env_id=ENV_ID, env_kwargs=ENV_KWARGS, experts_path=str(experts_path), out_dir=str(out),
        seed=5, bc=BCConfig(epochs=1, eval_episodes=0), ppo=PPO_TINY,
        dagger=DAggerConfig(**settings),  # type: ignore[arg-type]
    )


def fresh_model(dataset: ExpertDataset, seed: int = 0) -> tuple[PPO, VecNormalize]:
    """An untrained policy (the same weights for the same seed) with the dataset's frozen stats."""
    venv = make_vec_env(ENV_ID, ENV_KWARGS, 1, "dummy")
    normalizer = frozen_normalizer(venv, observation_stats(dataset.observations, 1e-3), 0.99)
    return build_ppo(normalizer, PPO_TINY, seed), normalizer


def parameters(model_or_path: PPO | Path) -> list[np.ndarray]:
    model = model_or_path if isinstance(model_or_path, PPO) else PPO.load(model_or_path)
    return [p.detach().numpy().copy() for p in model.policy.parameters()]


# --- pure functions ---------------------------------------------------------------------------


def test_agreement_on_a_hand_made_example() -> None:
    policy = np.array([[0.0, 0.0], [0.2, 0.0], [0.05, -0.05], [1.0, 0.1]])
    expert = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [1.0, 0.0]])
    a = action_agreement(policy, expert)
    # Squared differences: 0, 0.04, 0.0025 + 0.0025, 0.01 over 8 entries.
    assert a.action_mse == pytest.approx((0.04 + 0.005 + 0.01) / 8)
    # Within 0.1 in every component: rows 0, 2 and 3 (0.1 exactly counts); row 1 is 0.2 off.
    assert a.within_tolerance == pytest.approx(3 / 4)
    with pytest.raises(ValueError, match="two equal"):
        action_agreement(policy, expert[:2])


def test_beta_schedule_and_episode_draws() -> None:
    cfg = DAggerConfig(rounds=3, episodes_per_round=3, beta0=0.5, beta_decay=0.5)
    assert [cfg.beta(k) for k in range(3)] == [0.5, 0.25, 0.125]
    assert DAggerConfig().beta(0) == 0.0  # DAgger proper: the policy drives from round 0
    r0, r1 = round_specs(cfg, 5, 0), round_specs(cfg, 5, 1)
    assert r0 == round_specs(cfg, 5, 0)  # reproducible
    assert {s.seed for s in r0}.isdisjoint({s.seed for s in r1})  # rounds differ
    assert [s.seed for s in r0] != [s.seed for s in round_specs(cfg, 6, 0)]  # so do run seeds
    assert [s.beta for s in r1] == [0.25] * 3
    assert all(s.reset_options() == {} for s in r0)  # the environment's own scenario
    ranged = DAggerConfig(episodes_per_round=20, slope_deg_range=(20.0, 30.0), mu_range=(0.3, 0.4))
    options = [s.reset_options() for s in round_specs(ranged, 5, 0)]
    assert all(20.0 <= o["slope_deg"] <= 30.0 and 0.3 <= o["mu"] <= 0.4 for o in options)
    assert len({o["slope_deg"] for o in options}) == 20


@dataclass
class ConstantLearner:
    name: str = "constant"

    def reset(self, env: WairHuskyEnv) -> None:
        pass

    def act(self, obs: np.ndarray, env: WairHuskyEnv) -> np.ndarray:
        return np.full(3, 0.5, dtype=np.float32)


@pytest.mark.parametrize(("beta", "expert_share"), [(0.0, 0.0), (1.0, 1.0), (0.5, None)])
def test_mixture_executes_the_expert_with_probability_beta(beta: float, expert_share: float | None) -> None:
    mix = LearnerWithExpertMixture(ConstantLearner(), beta, seed=3)
    mix.reset(None)  # type: ignore[arg-type]  (neither the learner nor the mixture reads it)
    label = np.full(3, -0.5, dtype=np.float32)
    executed = np.array([mix.choose(np.zeros(3), label, None) for _ in range(400)])  # type: ignore[arg-type]
    from_expert = np.all(executed == label, axis=1)
    assert len(mix.learner_actions) == 400 and mix.expert_steps == int(from_expert.sum())
    if expert_share is not None:
        assert from_expert.mean() == expert_share
    else:
        assert 0.4 < from_expert.mean() < 0.6


# --- rollouts and labels --------------------------------------------------------------------


def test_labels_are_the_experts_and_the_executed_actions_the_policys(
    experts: tuple[ExpertDataset, Path], tmp_path: Path
) -> None:
    dataset, path = experts
    model, normalizer = fresh_model(dataset)
    learner = PolicyController.from_model(model.policy, normalizer)
    factory = ExpertFactory()
    rollouts = collect_round(train_config(path, tmp_path), 0, learner, None, factory)
    obs = np.concatenate([e.observations for e in rollouts.episodes])
    labels = np.concatenate([e.actions for e in rollouts.episodes])
    executed = np.concatenate([e.actions_executed for e in rollouts.episodes])
    assert len(obs) == rollouts.n_states > 0
    # The expert was asked at every visited state, and its answers are the labels.
    assert sum(e.calls for e in factory.made) == len(obs)
    np.testing.assert_array_equal(labels, np.array([fake_label(o) for o in obs]))
    # beta = 0: the policy's deterministic action was executed at every state.
    np.testing.assert_array_equal(executed, rollouts.learner_actions)
    np.testing.assert_allclose(executed, policy_action(model.policy, normalizer, obs), atol=1e-6)
    assert np.abs(executed - labels).max() > 0.1
    # beta = 1: the expert's label was executed everywhere; the policy's is still recorded.
    cfg = train_config(path, tmp_path, beta0=1.0)
    rollouts = collect_round(cfg, 0, learner, None, ExpertFactory())
    for e in rollouts.episodes:
        np.testing.assert_array_equal(e.actions_executed, e.actions)
    assert np.abs(rollouts.learner_actions - rollouts.labels).max() > 0.1


def test_mpc_labels_equal_an_independent_mpc_at_the_recorded_states(
    experts: tuple[ExpertDataset, Path], tmp_path: Path
) -> None:
    dataset, path = experts
    model, normalizer = fresh_model(dataset)
    learner = PolicyController.from_model(model.policy, normalizer)
    cfg = train_config(path, tmp_path, episodes_per_round=1)
    rollouts = collect_round(cfg, 0, learner, None, MPCController)
    (episode,), (spec,) = rollouts.episodes, rollouts.specs
    # Replaying the executed actions revisits the states; a fresh MPC asked there (every step,
    # as its re-planning clock needs) gives the recorded labels.
    env = gym.make(ENV_ID, **ENV_KWARGS)
    obs, _ = env.reset(seed=spec.seed, options=spec.reset_options())
    mpc = MPCController()
    mpc.reset(env.unwrapped)
    for k in range(len(episode)):
        np.testing.assert_array_equal(obs, episode.observations[k])
        np.testing.assert_allclose(mpc.act(obs, env.unwrapped), episode.actions[k], atol=1e-6)
        obs, *_ = env.step(episode.actions_executed[k])
    assert len(mpc.stats.solve_times_s) >= 2  # it re-planned from measured states
    assert not np.allclose(episode.actions, episode.actions_executed, atol=1e-3)


# --- rounds, aggregate and resume -----------------------------------------------------------


@pytest.fixture(scope="module")
def uninterrupted(
    experts: tuple[ExpertDataset, Path], tmp_path_factory: pytest.TempPathFactory
) -> tuple[DAggerResult, Path, list[np.ndarray], list[np.ndarray]]:
    dataset, path = experts
    out = tmp_path_factory.mktemp("dagger_full")
    model, normalizer = fresh_model(dataset)
    before = parameters(model)
    result = run_dagger(model, normalizer, dataset, train_config(path, out), out,
                        expert_factory=ExpertFactory())
    assert result is not None
    return result, out, before, parameters(model)


def test_the_aggregate_grows_by_exactly_the_labelled_states(
    experts: tuple[ExpertDataset, Path],
    uninterrupted: tuple[DAggerResult, Path, list[np.ndarray], list[np.ndarray]],
) -> None:
    dataset, _ = experts
    result, out, before, after = uninterrupted
    agg = ExpertDataset.load(out / DAGGER_DATASET)
    per_round = [r.labelled_states for r in result.rounds]
    episodes = agg.metadata["dagger"]["episodes"]
    assert [r.round for r in result.rounds] == [0, 1]
    assert per_round == [sum(e["steps"] for e in episodes if e["round"] == k) for k in (0, 1)]
    assert [r.labelled_states_total for r in result.rounds] == list(np.cumsum(per_round))
    assert len(agg) == len(dataset) + sum(per_round) and result.env_steps == sum(per_round)
    assert agg.n_episodes == dataset.n_episodes + 4
    n = len(dataset)
    np.testing.assert_array_equal(agg.observations[:n], dataset.observations)
    np.testing.assert_array_equal(agg.actions[:n], dataset.actions)
    # The appended part holds the expert's labels at the visited states.
    np.testing.assert_array_equal(agg.actions[n:], np.array([fake_label(o) for o in agg.observations[n:]]))
    assert json.loads((out / DAGGER_SUMMARY).read_text()) == json.loads(json.dumps(result.to_dict()))
    # The re-fits moved the weights, and dagger_policy.zip holds the final ones.
    assert any(not np.array_equal(a, b) for a, b in zip(before, after, strict=True))
    for a, b in zip(after, parameters(out / DAGGER_POLICY), strict=True):
        np.testing.assert_array_equal(a, b)


def test_resume_skips_finished_rounds_and_ends_where_an_uninterrupted_run_does(
    experts: tuple[ExpertDataset, Path],
    uninterrupted: tuple[DAggerResult, Path, list[np.ndarray], list[np.ndarray]],
    tmp_path: Path,
) -> None:
    dataset, path = experts
    full, full_dir, _, full_weights = uninterrupted
    config = train_config(path, tmp_path)
    model, normalizer = fresh_model(dataset)
    # Interrupted in round 1, before its first episode's expert existed.
    with pytest.raises(SimulatedCrashError):
        run_dagger(model, normalizer, dataset, config, tmp_path, expert_factory=ExpertFactory(fail_at=2))
    saved = ExpertDataset.load(tmp_path / DAGGER_DATASET)
    assert [r["round"] for r in saved.metadata["dagger"]["rounds"]] == [0]
    assert not round_policy_path(tmp_path, 1).exists()
    round0 = json.loads((tmp_path / DAGGER_SUMMARY).read_text())["rounds"]

    resumed_config = config.replace(resume=True)
    model, normalizer = fresh_model(dataset, seed=1)  # its weights are replaced by round 0's
    factory = ExpertFactory()
    result = run_dagger(model, normalizer, dataset, resumed_config, tmp_path, expert_factory=factory)
    assert result is not None and result.resumed_after_rounds == 1
    assert len(factory.made) == config.dagger.episodes_per_round  # round 1 only
    assert json.loads(json.dumps(result.to_dict()))["rounds"][0] == round0[0]  # not relabelled
    agg, full_agg = (ExpertDataset.load(d / DAGGER_DATASET) for d in (tmp_path, full_dir))
    for name in ("observations", "actions", "executed_actions", "episode_starts"):
        np.testing.assert_array_equal(getattr(agg, name), getattr(full_agg, name))
    for a, b in zip(parameters(model), full_weights, strict=True):
        np.testing.assert_array_equal(a, b)
    assert [r.action_mse for r in result.rounds] == [r.action_mse for r in full.rounds]

    # A finished run resumed again labels nothing.
    factory = ExpertFactory()
    again = run_dagger(*fresh_model(dataset), dataset, resumed_config, tmp_path, expert_factory=factory)
    assert again is not None and factory.made == [] and again.resumed_after_rounds == 2


def test_resume_refuses_an_aggregate_of_other_settings(
    experts: tuple[ExpertDataset, Path],
    uninterrupted: tuple[DAggerResult, Path, list[np.ndarray], list[np.ndarray]],
) -> None:
    dataset, path = experts
    _, out, _, _ = uninterrupted
    other = train_config(path, out, episodes_per_round=3).replace(resume=True)
    with pytest.raises(ValueError, match=r"other settings than this run's: dagger\.episodes_per_round differ"):
        run_dagger(*fresh_model(dataset), dataset, other, out, expert_factory=ExpertFactory())
    fewer = train_config(path, out, rounds=1).replace(resume=True)
    with pytest.raises(ValueError, match=r"holds 2 rounds, more than dagger\.rounds = 1"):
        run_dagger(*fresh_model(dataset), dataset, fewer, out, expert_factory=ExpertFactory())


# --- the command line -----------------------------------------------------------------------


def test_wair_train_runs_dagger_with_the_mpc_in_worker_processes(
    experts: tuple[ExpertDataset, Path], tmp_path: Path, caplog: pytest.LogCaptureFixture,
) -> None:
    dataset, path = experts
    out = tmp_path / "run"
    argv = [
        "--env", ENV_ID, "--env-kwargs", json.dumps(ENV_KWARGS), "--experts", str(path),
        "--out", str(out), "--seed", "2", "--bc-epochs", "2", "--bc-eval-episodes", "0",
        "--ppo-timesteps", "0", "--ppo-eval-episodes", "0", "--ppo-vec-env", "dummy",
        "--ppo-n-envs", "1", "--ppo-n-steps", "64", "--ppo-batch-size", "64",
        "--dagger-rounds", "2", "--dagger-episodes-per-round", "2", "--dagger-epochs", "1",
        "--dagger-workers", "2",
    ]
    caplog.set_level("INFO", logger="wair_gym.training")
    assert main(argv) == 0
    summary = json.loads((out / "train_summary.json").read_text())
    rounds = summary["dagger"]["rounds"]
    assert [r["round"] for r in rounds] == [0, 1] and summary["dagger"]["expert"] == "mpc"
    assert summary["dagger_env_steps"] == sum(r["labelled_states"] for r in rounds) > 0
    assert summary["expert_env_steps"] == len(dataset)
    assert summary["total_env_steps"] == len(dataset) + summary["dagger_env_steps"]
    assert all(r["labelling_time_s"] > 0.0 for r in rounds)
    assert "DAgger round 2/2" in caplog.text
    # PPO (here 0 steps) starts from the DAgger policy; bc_policy.zip stays the cloned one.
    final, refined, cloned = (parameters(out / n) for n in ("final_policy.zip", DAGGER_POLICY,
                                                            "bc_policy.zip"))
    for a, b in zip(final, refined, strict=True):
        np.testing.assert_array_equal(a, b)
    assert any(not np.array_equal(a, b) for a, b in zip(refined, cloned, strict=True))
    model, dagger_normalizer = load_policy(out, which="dagger")
    assert model.observation_space.shape == dataset.observations.shape[1:]
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    (events,) = (out / "tb").glob("events.out.tfevents.*")
    tb = EventAccumulator(str(events))
    tb.Reload()
    steps = [e.step for e in tb.Scalars("dagger/within_tolerance")]
    assert steps == [0, 1]
    assert [e.value for e in tb.Scalars("dagger/labelled_states_total")] == [
        float(r["labelled_states_total"]) for r in rounds
    ]

    # Resumed from a PPO checkpoint (the model then holds the checkpoint's weights), keep_best
    # falls back to the DAgger policy PPO started from, not to the cloned one.
    from wair_gym.training.dagger import read_dagger_result
    from wair_gym.training.run import start_weights

    checkpoint_model = PPO.load(out / "bc_policy.zip", device="cpu")
    with th.no_grad():
        for p in checkpoint_model.policy.parameters():
            p.add_(1.0)
    weights, obs_rms = start_weights(out, checkpoint_model, dagger_normalizer, True,
                                     read_dagger_result(out))
    for a, b in zip(weights.values(), refined, strict=True):
        np.testing.assert_array_equal(a.numpy(), b)
    np.testing.assert_array_equal(obs_rms.mean, dagger_normalizer.obs_rms.mean)


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--dagger-rounds", "-1"], "--dagger-rounds must be an integer in [0, 10000], got -1"),
        (["--dagger-episodes-per-round", "0"],
         "--dagger-episodes-per-round must be an integer in [1, 1000000], got 0"),
        (["--dagger-beta0", "1.5"], "--dagger-beta0 must be in [0, 1], got 1.5"),
        (["--dagger-beta-decay", "-0.1"], "--dagger-beta-decay must be in [0, 1], got -0.1"),
        (["--dagger-expert", "oracle"], "--dagger-expert must be one of 'mpc', 'collocation'"),
        (["--dagger-epochs", "0"], "--dagger-epochs must be an integer in [1, 1000000], got 0"),
        (["--dagger-workers", "-1"], "--dagger-workers must be an integer in [0, 256], got -1"),
        (["--dagger-slope-deg-range", "20", "10"], "--dagger-slope-deg-range must have low <= high"),
        (["--dagger-slope-deg-range", "20"], "--dagger-slope-deg-range must be a (low, high) pair"),
        (["--dagger-slope-deg-range", "5", "90"], "--dagger-slope-deg-range[1] must be in [0, 80]"),
        (["--dagger-mu-range", "0", "0.3"], "--dagger-mu-range[0] must be in (0, 2]"),
        (["--dagger-mu-range", "low", "0.3"], "--dagger-mu-range: expected two numbers or none"),
        (["--dagger-rounds", "1", "--env", "Pendulum-v1"],
         "dagger.rounds > 0 needs a WairHusky environment"),
        (["--dagger-rounds", "1", "--env-kwargs", '{"action_mode": "edf"}'],
         "dagger.rounds > 0 needs action_mode 'wrench'"),
    ],
)
def test_bad_dagger_flags_are_refused_naming_the_flag(
    flags: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    with pytest.raises(SystemExit) as exc:
        main(["--experts", str(tmp_path / "x.npz"), "--out", str(out), *flags])
    assert exc.value.code == 2
    assert any(message in line for line in capsys.readouterr().err.splitlines())
    assert not out.exists()  # refused before any work


def test_dagger_flags_config_yaml_and_resume_rules(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = build_parser().parse_args(
        ["--dagger-rounds", "3", "--dagger-slope-deg-range", "5", "25", "--dagger-mu-range", "none",
         "--dagger-expert", "collocation"]
    )
    config = config_from_args(args)
    assert config.dagger == DAggerConfig(rounds=3, slope_deg_range=(5.0, 25.0), expert="collocation")
    assert load_config(save_config(config, tmp_path / "c.yaml")) == config
    # A DAgger setting is part of what a resumed run must share.
    assert [name for name, _, _ in config_differences(config, TrainConfig())] == [
        "dagger.expert", "dagger.rounds", "dagger.slope_deg_range"
    ]
    with pytest.raises(SystemExit):
        main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    for name, doc in field_docs(DAggerConfig).items():
        assert "--dagger-" + name.replace("_", "-") in text
        assert doc.split("(")[0].strip()[:30] in text, name
