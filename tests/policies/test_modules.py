"""Masked grid RLModule: masked actions are never sampled; empty masks stay finite; spaces are validated."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
from ray.rllib.core.columns import Columns
from ray.rllib.core.distribution.torch.torch_distribution import TorchCategorical

from crowdgrid.policies.modules import MaskedGridModule, RandomMaskedModule, mask_logits

GRID = (6, 6, 4)


def _spaces(n=5):
    obs = gym.spaces.Dict(
        {
            "observation": gym.spaces.Box(0.0, 1.0, GRID, np.float32),
            "action_mask": gym.spaces.Box(0, 1, (n,), np.int8),
        }
    )
    return obs, gym.spaces.Discrete(n)


@pytest.mark.parametrize("encoder", ["mlp", "cnn"])
def test_masked_actions_never_sampled(encoder):
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    obs_space, act_space = _spaces()
    module = MaskedGridModule(
        observation_space=obs_space,
        action_space=act_space,
        model_config={"encoder": encoder, "hidden": (32,)},
    )
    n = 10_000
    masks = rng.integers(0, 2, size=(n, 5)).astype(np.int8)
    masks[np.arange(n), rng.integers(0, 5, size=n)] = 1  # at least one legal action per row
    grid = rng.integers(0, 2, size=(n, *GRID)).astype(np.float32)
    batch = {Columns.OBS: {"observation": torch.as_tensor(grid), "action_mask": torch.as_tensor(masks)}}
    with torch.no_grad():
        out = module.forward_exploration(batch)
    logits = out[Columns.ACTION_DIST_INPUTS]
    actions = TorchCategorical.from_logits(logits).sample().numpy()
    assert actions.shape == (n,)
    assert np.all(masks[np.arange(n), actions] == 1)
    probs = torch.softmax(logits, -1).numpy()
    assert np.all(probs[masks == 0] == 0.0)  # exactly zero, not just small
    # every legal action of a row is reachable: the empirical legal-action coverage is non-trivial
    assert len(np.unique(actions)) == 5


def test_empty_mask_gives_finite_distribution_and_values():
    obs_space, act_space = _spaces()
    module = MaskedGridModule(
        observation_space=obs_space, action_space=act_space, model_config={"hidden": (8,)}
    )
    batch = {
        Columns.OBS: {
            "observation": torch.zeros((3, *GRID)),
            "action_mask": torch.zeros((3, 5), dtype=torch.int8),
        }
    }
    with torch.no_grad():
        out = module.forward_train(batch)
        values = module.compute_values(batch)
        cost_values = module.compute_cost_values(batch)
    dist = TorchCategorical.from_logits(out[Columns.ACTION_DIST_INPUTS])
    assert torch.isfinite(dist.entropy()).all() and torch.isfinite(values).all()
    assert values.shape == cost_values.shape == (3,)
    logits = mask_logits(torch.zeros(2, 3), torch.tensor([[1, 0, 1], [0, 0, 0]]))
    assert logits[0, 1] == -1e9 and torch.all(logits[1] == 0)


def test_cost_critic_is_separate():
    obs_space, act_space = _spaces()
    module = MaskedGridModule(
        observation_space=obs_space, action_space=act_space, model_config={"hidden": (8,)}
    )
    cost_ids = {id(p) for p in module.cost_critic_parameters()}
    other = [p for p in module.parameters() if id(p) not in cost_ids]
    assert cost_ids and other
    batch = {
        Columns.OBS: {
            "observation": torch.rand((4, *GRID)),
            "action_mask": torch.ones((4, 5), dtype=torch.int8),
        }
    }
    module.compute_cost_values(batch).sum().backward()
    assert all(p.grad is None for p in other)


def test_bad_spaces_raise():
    with pytest.raises(ValueError, match="action_mask"):
        MaskedGridModule(
            observation_space=gym.spaces.Box(0, 1, GRID, np.float32), action_space=gym.spaces.Discrete(5)
        )
    obs_space, act_space = _spaces(4)
    with pytest.raises(ValueError, match="does not match"):
        MaskedGridModule(observation_space=obs_space, action_space=gym.spaces.Discrete(5))


def test_random_masked_module_picks_legal_actions():
    obs_space, act_space = _spaces()
    module = RandomMaskedModule(observation_space=obs_space, action_space=act_space)
    masks = torch.tensor([[0, 0, 1, 0, 0], [0, 0, 0, 0, 0]] * 500, dtype=torch.int8)
    out = module.forward_inference(
        {Columns.OBS: {"observation": torch.zeros((1000, *GRID)), "action_mask": masks}}
    )
    actions = out[Columns.ACTIONS].numpy()
    assert np.all(actions[0::2] == 2) and np.all(actions[1::2] == 4)
