"""Grid presets: validation (schedules included), YAML round trip, and schedules reaching RLlib's config."""

from __future__ import annotations

import pytest

from crowdgrid.policies.presets import Preset, get_preset, load_preset, preset_names, save_preset


def test_grid_presets_registered_and_round_trip(tmp_path):
    names = preset_names()
    for name in ("grid", "grid-v2", "grid-v3", "grid-cnn", "grid-lag", "grid-lag-v2", "grid-lag-v3", "tiny"):
        assert name in names
        preset = get_preset(name)
        assert load_preset(save_preset(preset, tmp_path / f"{name}.yaml")) == preset
    v2 = get_preset("grid-v2")
    assert v2.entropy_coeff[0] == [0, 0.01] and v2.entropy_coeff[-1][1] == 0.0
    assert v2.lr[0][0] == 0 and v2.lr[-1][1] < v2.lr[0][1]


@pytest.mark.parametrize(
    ("field", "value", "needle"),
    [
        ("lr", [[100, 1e-3]], "start at env step 0"),
        ("lr", [[0, 1e-3], [0, 1e-4]], "increasing"),
        ("entropy_coeff", [[0, -0.1]], "entropy_coeff schedule values"),
        ("entropy_coeff", [[0]], "pairs"),
        ("lr", [], "non-empty"),
        ("lr", -1.0, "lr must be"),
        ("entropy_coeff", float("nan"), "entropy_coeff must be"),
    ],
)
def test_bad_schedules_raise_naming_the_field(field, value, needle):
    with pytest.raises(ValueError, match=needle):
        Preset(name="x", **{field: value})


def test_schedule_tuples_normalised_and_passed_to_rllib():
    pytest.importorskip("ray.rllib")
    from crowdgrid.policies.train import build_config

    preset = Preset(name="s", lr=((0, 1e-3), (1000, 1e-4)), entropy_coeff=((0, 0.02), (500, 0.0)))
    assert preset.lr == [[0, 1e-3], [1000, 1e-4]]
    config = build_config("crowdgrid/ConstructionSite-v0", "ppo", preset)
    assert config.lr == [[0, 1e-3], [1000, 1e-4]]
    assert config.entropy_coeff == [[0, 0.02], [500, 0.0]]
