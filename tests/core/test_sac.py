"""SAC on the relaxed problem: config validation, the squashed Gaussian, learning, determinism, resume."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from armforge.errors import ConfigError
from armforge.objective import Weights
from armforge.rl.artifacts import load_policy
from armforge.rl.configs import SACConfig
from armforge.rl.sac import VariableEncoder, from_bounds, new_relaxed_learner, relaxed_inputs, to_bounds
from armforge.rl.training import Progress, train

FAST = {"random_steps": 150, "batch_size": 64, "validate_every": 25, "checkpoint_every": 20, "links": 2}


def _train(tmp: Path, episodes: int, seed: int = 0, resume: bool = False, **extra: object) -> dict[str, torch.Tensor]:
    result = train("sac-relaxed", catalog="hebi-x", episodes=episodes, seed=seed, weights=Weights(),
                   hyperparameters={**FAST, **extra}, out_dir=tmp, resume=resume)
    return load_policy(result.policy_path).state_dicts["actor"]


@pytest.mark.parametrize("field, value", [("tau", 0.0), ("batch_size", 0), ("gamma", 1.5), ("hidden", ()),
                                          ("log_std_min", 3.0), ("links", 11)])
def test_config_refuses_out_of_range_values(field: str, value: object) -> None:
    with pytest.raises(ConfigError):
        SACConfig(**{field: value})  # type: ignore[arg-type]


def test_unknown_hyperparameter_is_named(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="learning_rat"):
        train("sac-relaxed", catalog="hebi-x", episodes=1, seed=0, hyperparameters={"learning_rat": 1e-3},
              out_dir=tmp_path)


def test_bounds_round_trip_and_squashed_samples_stay_inside() -> None:
    low, high = np.array([0.0, 0.0]), np.array([0.75, 2 * math.pi])
    values = np.array([0.3, 5.0])
    np.testing.assert_allclose(to_bounds(from_bounds(values, low, high), low, high), values)
    learner = new_relaxed_learner(SACConfig(links=2), seed=0)
    x = relaxed_inputs(np.random.default_rng(0).random((256, 7)), np.zeros((256, 2)), np.full((256, 2), 0.5), 2)
    u, log_prob = learner.actor.sample(x, torch.Generator().manual_seed(0))
    assert u.shape == (256, 2) and log_prob.shape == (256,)
    assert torch.all(u.abs() < 1) and torch.all(torch.isfinite(log_prob))


def test_the_actor_s_noise_is_what_a_sample_draws() -> None:
    """`Actor.noise(batch)` draws what `sample` draws for that batch and leaves the generator where `sample` does:
    the hybrid's trainer draws only the noise for steps whose u it will not use, and its tensors stay the same."""
    learner = new_relaxed_learner(SACConfig(links=2), seed=0)
    x = relaxed_inputs(np.random.default_rng(1).random((3, 7)), np.zeros((3, 2)), np.full((3, 2), 0.5), 2)
    sampled, drawn = torch.Generator().manual_seed(5), torch.Generator().manual_seed(5)
    with torch.no_grad():
        u, _ = learner.actor.sample(x, sampled)
        noise = learner.actor.noise(3, drawn)
        mean, log_std = learner.actor(x)
    assert torch.equal(sampled.get_state(), drawn.get_state())
    torch.testing.assert_close(u, torch.tanh(mean + log_std.exp() * noise), rtol=0, atol=0)


def test_per_type_preprocessing_gives_equal_size_features_and_zeros_for_other_types() -> None:
    encoder = VariableEncoder((2, 3), slots=4, feature_size=5)
    variables = torch.randn(1, 4, 3)
    types = torch.tensor([[[1.0, 0.0], [0.0, 1.0], [0.0, 0.0], [0.0, 0.0]]])
    out = encoder(variables, types).reshape(4, 5)
    assert out.shape == (4, 5)
    assert torch.all(out[2:] == 0)  # discrete or empty slots give zero features
    with torch.no_grad():
        expected = torch.relu(encoder.layers[0](variables[0, 0, :2]))
    torch.testing.assert_close(out[0], expected)


def test_the_actor_step_leaves_the_critic_alone_and_equals_the_plain_one() -> None:
    """update_actor takes the critic's gradients off for its loss: the actor and temperature end bit for bit
    where the plain step (every gradient computed) puts them, and the critic has no gradients and trains again."""
    from armforge.rl.sac import Inputs

    learner, plain = new_relaxed_learner(SACConfig(links=3), seed=0), new_relaxed_learner(SACConfig(links=3), seed=0)
    gen = torch.Generator().manual_seed(3)
    x = Inputs(torch.randn(16, 5, generator=gen), torch.rand(16, 3, 2, generator=gen), torch.ones(16, 3, 1))
    learner.update_actor(x, torch.Generator().manual_seed(1))
    u, log_prob = plain.actor.sample(x, torch.Generator().manual_seed(1))
    loss = (plain.log_alpha.exp().detach() * log_prob - plain.critic.min_q(x, u)).mean()
    plain.actor_opt.zero_grad()
    loss.backward()
    assert any(p.grad is not None for p in plain.critic.parameters())  # the plain step computes them
    plain.actor_opt.step()
    plain.alpha_opt.zero_grad()
    (-(plain.log_alpha * (log_prob.detach() + plain.target_entropy)).mean()).backward()
    plain.alpha_opt.step()
    for mine, theirs in zip(learner.actor.state_dict().values(), plain.actor.state_dict().values(), strict=True):
        torch.testing.assert_close(mine, theirs, rtol=0, atol=0)
    assert float(learner.log_alpha.detach()) == float(plain.log_alpha.detach())
    assert all(p.grad is None and p.requires_grad for p in learner.critic.parameters())


@pytest.mark.slow
def test_sac_learns_the_relaxed_problem(tmp_path: Path) -> None:
    """From random (about 0 successes) to solving most validation ranges within a few hundred episodes."""
    seen: list[Progress] = []

    def remember(progress: Progress) -> bool:
        seen.append(progress)
        return True

    result = train("sac-relaxed", catalog="hebi-x", episodes=250, seed=0, weights=Weights(),
                   hyperparameters=FAST, out_dir=tmp_path, callback=remember)
    early = [p.success_rate for p in seen if p.episode == 50][0]
    assert early < 0.1  # uniform random links hit a 10% x 10% range about 1% of the time
    # Sampled (exploring) actions over the last 100 episodes: random links hit a range ~1 % of the time;
    # with seeds 0-7 the trained rate was 0.22-0.30 (HEBI link masses, 2026-12-16), so 0.15 is learning, not luck.
    assert result.summary["success_rate"] >= 0.15
    assert result.summary["validation_success"] >= 0.8  # greedy actions on the five validation ranges


@pytest.mark.slow
def test_sac_solves_a_fixed_range(tmp_path: Path) -> None:
    from armforge.rl.sac import train_relaxed

    result = train_relaxed(catalog="hebi-x", episodes=400, seed=1, weights=Weights(), hyperparameters=FAST,
                           out_dir=tmp_path, goal=(0.3, 0.6))
    assert result.summary["success_rate"] >= 0.7


def test_training_is_deterministic_under_a_seed(tmp_path: Path) -> None:
    a = _train(tmp_path / "a", 30, random_steps=20)
    b = _train(tmp_path / "b", 30, random_steps=20)
    c = _train(tmp_path / "c", 30, seed=1, random_steps=20)
    for name in a:
        torch.testing.assert_close(a[name], b[name], rtol=0, atol=0)
    assert any(not torch.equal(a[n], c[n]) for n in a)


def test_resume_continues_exactly(tmp_path: Path) -> None:
    straight = _train(tmp_path / "straight", 40, random_steps=20)
    _train(tmp_path / "split", 20, random_steps=20)
    resumed = _train(tmp_path / "split", 40, resume=True, random_steps=20)
    for name in straight:
        torch.testing.assert_close(straight[name], resumed[name], rtol=0, atol=0)
    def episodes(run: str) -> list[str]:
        lines = (tmp_path / run / "metrics.jsonl").read_text().splitlines()
        return [line for line in lines if "validation" not in json.loads(line)]

    # the same episode records; the split run also validated at its stop (episode 20)
    assert episodes("split") == episodes("straight")


def test_resume_refuses_other_hyperparameters(tmp_path: Path) -> None:
    _train(tmp_path, 5, random_steps=5)
    with pytest.raises(ConfigError, match="other hyperparameters"):
        _train(tmp_path, 10, resume=True, random_steps=6)


def test_callback_false_stops_cleanly_with_an_artifact(tmp_path: Path) -> None:
    result = train("sac-relaxed", catalog="hebi-x", episodes=100, seed=0, hyperparameters=FAST,
                   out_dir=tmp_path, callback=lambda p: p.episode < 7)
    assert result.stopped and result.episodes == 7
    artifact = load_policy(result.policy_path)
    assert artifact.metadata["algorithm"] == "sac-relaxed" and artifact.metadata["episodes"] == 7
    assert (tmp_path / "checkpoint.pt").exists()
