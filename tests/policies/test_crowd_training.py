"""Smoke training of the crowd presets on the crowd env (tiny batch, 3 humans); the preset table."""

from __future__ import annotations

import math

import pytest

pytest.importorskip("ray.rllib")
pytest.importorskip("torch")

from crowdgrid.policies.crowd_module import CrowdAttentionGRUModule  # noqa: E402
from crowdgrid.policies.crowd_presets import CROWD_ALGOS, crowd_preset, smoke_preset  # noqa: E402
from crowdgrid.policies.presets import get_preset, load_preset, save_preset  # noqa: E402

pytestmark = pytest.mark.rllib

TINY_ENV = {"num_humans": 3, "max_steps": 12}  # 12-step episodes: several finish in a 32-step iteration


def test_presets_registered_with_the_seed_variants(tmp_path):
    for name in ("rl_no_aci", "rl_aci", "ours"):
        for suffix, predictor in (("", "cv"), ("-learned", "learned")):
            p = get_preset(name + suffix)
            assert p.family == "crowd" and p.env_config["predictor"] == predictor
            assert p.env_config["uncertainty"] == "dtaci"
            assert p.model_config["use_radii"] == (name != "rl_no_aci")
            assert p.train_batch_size == p.num_envs_per_env_runner * (p.model_config["max_seq_len"] - 1)
            assert load_preset(save_preset(p, tmp_path / f"{p.name}.yaml")) == p
    assert CROWD_ALGOS["ours"] == "ppo-lag" and CROWD_ALGOS["rl_aci"] == "ppo"
    assert get_preset("ours").lagrange["cost_limit"] == 0.4
    assert get_preset("rl_no_aci").lagrange == {}
    with pytest.raises(ValueError, match="variant"):
        crowd_preset("ours_v2")
    with pytest.raises(ValueError, match="predictor"):
        crowd_preset("ours", predictor="gst")


def test_two_iterations_of_ours_report_cost_lambda_success(ray_session):
    from crowdgrid.policies.train import build_config, flatten_result

    preset = smoke_preset("ours")
    preset = preset.replace(env_config={**preset.env_config, **TINY_ENV})
    algo = build_config("crowdgrid/CrowdNav-v0", "ppo-lag", preset, seed=0).build_algo()
    try:
        assert isinstance(algo.get_module(), CrowdAttentionGRUModule)
        # The env runner feeds the module [B, ...] (no per-item time-rank connectors; see build_config).
        names = [type(c).__name__ for c in algo.env_runner._env_to_module.connectors]
        assert "AddTimeDimToBatchAndZeroPad" not in names and "BatchIndividualItems" in names, names
        rows = [flatten_result(algo.train()) for _ in range(2)]
    finally:
        algo.stop()
    last = rows[-1]
    assert last["timesteps"] >= 2 * preset.train_batch_size
    for key in ("cost", "lambda", "success", "cvf_loss", "return_mean"):
        assert math.isfinite(last[key]), (key, last)
    assert 0.0 <= last["success"] <= 1.0
    assert last["cost"] >= 0.0 and last["lambda"] >= 0.0
    # λ was updated from λ₀ = 0.1 once episode costs were available (Adam moves it by ~lr per iteration).
    assert last["lambda"] != pytest.approx(0.1, abs=1e-6)
