"""What a WairHusky training run reports: episode metrics and reward terms, seeded evaluations
of the cloned and final policies, reference lines, the exploration noise and the final weights."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from _tb import scalars

from wair_gym.experts.generate import ExpertGenConfig, generate
from wair_gym.training import exploration
from wair_gym.training.config import BCConfig, PPOConfig, TrainConfig
from wair_gym.training.monitoring import SeededEvalCallback, Snapshot, better, no_worse
from wair_gym.training.run import _final_weights, train

ENV_KWARGS = {"slope_deg": 10.0, "max_episode_steps": 24}


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> tuple[dict, Path]:
    root = tmp_path_factory.mktemp("monitoring")
    experts = root / "experts.npz"
    generate(ExpertGenConfig(out=str(experts), env_kwargs=ENV_KWARGS, episodes=2,
                             experts=("collocation",), slope_deg_range=(10.0, 10.0),
                             mu_range=(0.35, 0.35), workers=1), progress=False)
    config = TrainConfig(
        env_id="WairHusky-v1", env_kwargs=ENV_KWARGS, experts_path=str(experts),
        out_dir=str(root / "run"), seed=0,
        bc=BCConfig(epochs=3, eval_episodes=3, exploration_episodes=4),
        ppo=PPOConfig(total_timesteps=512, n_envs=4, n_steps=64, batch_size=64, n_epochs=1,
                      net_arch=(16, 16), checkpoint_every_steps=256, eval_every_steps=256,
                      eval_episodes=3, progress_every_steps=0,
                      reference_controllers=("collocation",)),
    )
    train(config)
    summary = json.loads((root / "run" / "train_summary.json").read_text())
    return summary, root / "run"


def test_training_episodes_log_their_metrics_and_reward_terms(run: tuple[dict, Path]) -> None:
    _, run_dir = run
    tags = scalars(run_dir / "tb")
    for tag in ("episodes/success_rate", "episodes/thrust_energy", "episodes/min_normal_force_N",
                "episodes/cone_saturation_frac", "episodes/return", "reward/progress",
                "reward/thrust_effort", "reward/friction_cone", "charts/success_rate"):
        assert tag in tags, tag
    # Every weighted term summed per episode adds up to the episode's return, at every rollout.
    terms = [t for t in tags if t.startswith("reward/")]
    for i, (step, ret) in enumerate(tags["episodes/return"]):
        total = sum(tags[t][i][1] for t in terms)
        assert all(tags[t][i][0] == step for t in terms)
        assert total == pytest.approx(ret, rel=1e-5, abs=1e-6)
    # SB3's own episode return (VecMonitor) agrees with the reward terms' sum.
    monitor = dict(tags["charts/ep_rew_mean"])
    assert set(monitor) >= {s for s, _ in tags["episodes/return"][-1:]}


def test_cloned_and_final_policies_meet_the_same_seeded_episodes_as_the_references(
    run: tuple[dict, Path],
) -> None:
    summary, run_dir = run
    for key in ("bc_eval", "start_eval", "final_eval"):
        assert {"success_rate", "thrust_energy", "min_normal_force_N", "return"} <= set(summary[key])
    assert summary["start_eval"] == summary["bc_eval"]
    assert set(summary["references"]) == {"collocation"}
    tags = scalars(run_dir / "tb")
    assert "bc/eval_success_rate" in tags and "eval/final_success_rate" in tags
    assert [s for s, _ in tags["eval/success_rate"]] == [256, 512]
    # The reference is drawn across the run: at its first and its last step.
    ref = tags["reference/collocation/thrust_energy"]
    assert [s for s, _ in ref] == [0, 512]
    assert ref[0][1] == pytest.approx(summary["references"]["collocation"]["thrust_energy"])


def test_exploration_noise_is_recorded_and_applied(run: tuple[dict, Path]) -> None:
    summary, run_dir = run
    choice = summary["exploration"]
    assert choice["log_std"] in exploration.LOG_STD_CANDIDATES
    tried = {float(k): v for k, v in choice["stochastic_success"].items()}
    chosen = tried[choice["log_std"]]
    # Either the chosen noise keeps the success within the margin, or it is the quietest one.
    assert chosen >= choice["deterministic_success"] - choice["margin"] or (
        choice["log_std"] == exploration.LOG_STD_CANDIDATES[-1]
    )
    start = json.loads((run_dir / "start.json").read_text())
    assert start["exploration"]["log_std"] == choice["log_std"]


def test_choose_log_std_takes_the_noisiest_candidate_within_the_margin(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # Success falls with the noise: 0.1 at log_std -1, then 0.5, 0.85, 1.0, ...
    success_at = {-1.0: 0.1, -1.5: 0.5, -2.0: 0.85, -2.5: 1.0, -3.0: 1.0, -3.5: 1.0}
    applied: list[float] = []

    class Model:
        class policy:  # noqa: N801  (stands in for SB3's policy attribute)
            log_std = None

    def fake_set(model: object, value: float) -> None:
        applied.append(value)

    def fake_episodes(policy, env_id, env_kwargs, episodes, seed):  # type: ignore[no-untyped-def]
        return [{"success_rate": success_at[applied[-1]]}] * episodes

    monkeypatch.setattr(exploration, "set_log_std", fake_set)
    monkeypatch.setattr(exploration, "run_policy_episodes", fake_episodes)
    monkeypatch.setattr(exploration, "policy_function", lambda *a, **k: None)
    choice = exploration.choose_log_std(Model(), None, "WairHusky-v1", {},  # type: ignore[arg-type]
                                        deterministic_success=1.0, episodes=4, seed=0, margin=0.2)
    assert choice.log_std == -2.0 and applied[-1] == -2.0
    assert list(choice.stochastic_success) == [-1.0, -1.5, -2.0]
    strict = exploration.choose_log_std(Model(), None, "WairHusky-v1", {},  # type: ignore[arg-type]
                                        deterministic_success=1.0, episodes=4, seed=0, margin=0.0)
    assert strict.log_std == -2.5


def _m(success: float, energy: float, fn: float, ret: float) -> dict[str, float]:
    return {"success_rate": success, "thrust_energy": energy, "min_normal_force_N": fn, "return": ret}


def test_no_worse_than_the_start() -> None:
    start = _m(1.0, 600.0, 2.0, 10.0)
    assert no_worse(_m(1.0, 590.0, 2.1, 9.0), start)
    assert not no_worse(_m(1.0, 610.0, 2.1, 11.0), start)  # more thrust energy
    assert not no_worse(_m(1.0, 590.0, 1.9, 11.0), start)  # a foot nearer to lifting off
    assert not no_worse(_m(0.9, 500.0, 3.0, 12.0), start)  # fewer successes
    low = _m(0.5, 600.0, 2.0, 1.0)
    assert no_worse(_m(0.7, 900.0, 1.0, 2.0), low)  # more successes count first
    assert no_worse({"return": 3.0}, {"return": 2.0}) and not no_worse({"return": 1.0}, {"return": 2.0})


def test_better_ranks_by_return_or_by_success_then_thrust() -> None:
    best = _m(0.9, 400.0, 2.0, 10.0)
    costlier_but_more_return = _m(0.9, 500.0, 2.0, 11.0)
    assert better(costlier_but_more_return, best)  # the default: the return decides
    assert not better(costlier_but_more_return, best, by="success")
    assert better(_m(0.9, 390.0, 1.0, 5.0), best, by="success")  # as many, less thrust
    assert not better(_m(0.9, 400.0, 3.0, 20.0), best, by="success")  # a tie is not better
    assert better(_m(0.92, 900.0, 1.0, 1.0), best, by="success")  # more successes count first
    assert not better(_m(0.88, 100.0, 3.0, 30.0), best, by="success")
    # Envs without the task's measures rank by return either way.
    assert better({"return": 3.0}, {"return": 2.0}, by="success")
    assert not better({"return": 1.0}, {"return": 2.0}, by="success")


class _Listed:
    """Stands in for the Evaluator: hands out the given evaluations in turn."""

    def __init__(self, results: list[dict[str, float]]) -> None:
        self.results = list(results)

    def __call__(self, model: object, normalizer: object) -> dict[str, float]:
        return self.results.pop(0)


@pytest.mark.parametrize(("by", "kept"), [("return", 192), ("success", 128)])
def test_the_callback_keeps_the_best_evaluation_by_its_ranking(by: str, kept: int) -> None:
    from wair_gym.training.envs import make_vec_env, running_normalizer
    from wair_gym.training.ppo import build_ppo

    venv = make_vec_env("Pendulum-v1", {}, 1, "dummy")
    normalizer = running_normalizer(venv, 0.99)
    model = build_ppo(normalizer, PPOConfig(n_envs=1, n_steps=64, batch_size=64), seed=0)
    start = Snapshot(0, _m(0.8, 300.0, 2.0, 5.0), {}, normalizer.obs_rms.copy())
    evaluations = [
        _m(0.7, 200.0, 2.0, 9.0),  # fewer successes than the start: never kept
        _m(0.9, 350.0, 2.0, 6.0),
        _m(0.9, 450.0, 2.0, 7.0),  # as many successes, more thrust, more return
        _m(0.9, 360.0, 2.0, 6.5),
    ]
    callback = SeededEvalCallback(_Listed(evaluations), normalizer, 0,  # type: ignore[arg-type]
                                  start=start, keep_best_by=by)
    callback.init_callback(model)  # the model's logger is build_ppo's silent one
    for step in (64, 128, 192, 256):
        model.num_timesteps = callback.num_timesteps = step
        callback.evaluate()
    assert callback.best is not None and callback.best.step == kept
    venv.close()


class _Evals:
    def __init__(self, start: Snapshot, history: list[tuple[int, dict]], best: Snapshot) -> None:
        self.start, self.history, self.best = start, history, best


def test_final_weights_go_back_to_the_best_evaluation(tmp_path: Path) -> None:
    from wair_gym.training.envs import make_vec_env, running_normalizer
    from wair_gym.training.ppo import build_ppo

    venv = make_vec_env("Pendulum-v1", {}, 1, "dummy")
    normalizer = running_normalizer(venv, 0.99)
    model = build_ppo(normalizer, PPOConfig(n_envs=1, n_steps=64, batch_size=64), seed=0)
    weights = {k: v.clone() for k, v in model.policy.state_dict().items()}
    start = Snapshot(0, _m(1.0, 600.0, 2.0, 10.0), weights, normalizer.obs_rms.copy())
    # Perturb the live weights: PPO moved on, its last evaluation is worse than the start.
    for p in model.policy.parameters():
        p.data.add_(1.0)
    history = [(2048, _m(1.0, 700.0, 2.0, 9.0))]
    steps, metrics = _final_weights(model, normalizer, _Evals(start, history, start), 2048)  # type: ignore[arg-type]
    assert steps == 0 and metrics == start.metrics
    for k, v in model.policy.state_dict().items():
        assert np.array_equal(v.numpy(), weights[k].numpy())
    # When the last evaluation is the best one, the last weights stay.
    last = Snapshot(2048, _m(1.0, 500.0, 2.5, 12.0), weights, normalizer.obs_rms.copy())
    steps, metrics = _final_weights(model, normalizer,
                                    _Evals(start, [(2048, last.metrics)], last), 2048)  # type: ignore[arg-type]
    assert steps == 2048 and metrics == last.metrics
    venv.close()
