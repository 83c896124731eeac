"""The crowd RLModule on synthetic observation batches laid out as the crowd env's (no Ray started)."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("ray.rllib")
gym = pytest.importorskip("gymnasium")

from ray.rllib.core.columns import Columns  # noqa: E402

from crowdgrid.policies.crowd_module import CrowdAttentionGRUModule, count_parameters  # noqa: E402

pytestmark = pytest.mark.rllib

N_O, K = 20, 5
PAD = 15.0
TOL = {"rtol": 1e-5, "atol": 1e-6}
"""Tolerance for module outputs compared across batch positions, batch contents or input layouts: the
matmuls run on BLAS / vector kernels, and PyTorch does not promise bit-equal rows across batch positions,
shapes or CPUs (rows differed in the last bit on an AMD EPYC). ``torch.equal`` stays only where a value is
set exactly (masked outputs, the fixed log-std)."""


def _space(k: int = K) -> gym.spaces.Dict:
    inf = np.inf
    return gym.spaces.Dict(
        {
            "robot_node": gym.spaces.Box(-inf, inf, (1, 7), np.float32),
            "temporal_edges": gym.spaces.Box(-inf, inf, (1, 2), np.float32),
            "spatial_edges": gym.spaces.Box(-inf, inf, (N_O, 2 * (k + 1)), np.float32),
            "conformity_scores": gym.spaces.Box(0.0, 1.0, (N_O, k), np.float32),
            "visible_masks": gym.spaces.Box(0.0, 1.0, (N_O,), np.float32),
            "detected_human_num": gym.spaces.Box(0.0, float(N_O), (1,), np.float32),
        }
    )


def _module(**cfg) -> CrowdAttentionGRUModule:
    torch.manual_seed(0)
    return CrowdAttentionGRUModule(
        observation_space=_space(),
        action_space=gym.spaces.Box(-np.inf, np.inf, (2,), np.float32),
        model_config=cfg,
    )


def _obs(rng: np.random.Generator, n_visible: list[int], T: int = 1) -> dict[str, np.ndarray]:
    """A (B, T) batch: env b has n_visible[b] humans in the first rows, the rest padded as the env pads."""
    B = len(n_visible)
    se = np.full((B, T, N_O, 2 * (K + 1)), PAD, np.float32)
    cs = np.zeros((B, T, N_O, K), np.float32)
    vm = np.zeros((B, T, N_O), np.float32)
    for b, n in enumerate(n_visible):
        cur = rng.uniform(-5, 5, (T, n, 1, 2))
        vel = rng.uniform(-1, 1, (T, n, 1, 2))
        steps = np.arange(K + 1)[None, None, :, None] * 0.25
        se[b, :, :n] = (cur + steps * vel).reshape(T, n, 2 * (K + 1))
        cs[b, :, :n] = rng.uniform(0, 1, (T, n, K))
        vm[b, :, :n] = 1.0
    node = np.zeros((B, T, 1, 7), np.float32)
    node[..., 0:2] = rng.uniform(-6, 6, (B, T, 1, 2))
    node[..., 2] = 0.3
    node[..., 3:5] = rng.uniform(-6, 6, (B, T, 1, 2))
    node[..., 5] = 1.0
    node[..., 6] = np.pi / 2
    return {
        "robot_node": node,
        "temporal_edges": rng.uniform(-1, 1, (B, T, 1, 2)).astype(np.float32),
        "spatial_edges": se,
        "conformity_scores": cs,
        "visible_masks": vm,
        "detected_human_num": vm.sum(-1, keepdims=True),
    }


def _run(m: CrowdAttentionGRUModule, obs: dict[str, np.ndarray], h: torch.Tensor | None = None):
    o = {k: torch.as_tensor(v) for k, v in obs.items()}
    B = obs["robot_node"].shape[0]
    batch = {Columns.OBS: o, Columns.STATE_IN: {"h": torch.zeros(B, m.gru_hidden) if h is None else h}}
    with torch.no_grad():
        out = m.forward_train(batch)
        v = m.compute_values(batch, out[Columns.EMBEDDINGS])
        c = m.compute_cost_values(batch)
    return out[Columns.ACTION_DIST_INPUTS], v, c, out[Columns.STATE_OUT]["h"]


@pytest.mark.parametrize("cost_critic", ["separate", "shared"])
def test_forward_0_1_20_visible_padded_rows_do_not_matter(cost_critic):
    m = _module(cost_critic=cost_critic)
    rng = np.random.default_rng(0)
    obs = _obs(rng, [0, 1, 20, 7])
    ref = _run(m, obs)
    assert ref[0].shape == (4, 1, 4) and ref[1].shape == (4, 1) and ref[2].shape == (4, 1)
    assert ref[3].shape == (4, 128)
    for t in ref:
        assert torch.isfinite(t).all()
    # Overwrite every padded row (positions and radii) with garbage: nothing may change.
    junk = {k: v.copy() for k, v in obs.items()}
    pad = junk["visible_masks"] < 0.5
    junk["spatial_edges"][pad] = rng.normal(0, 100, junk["spatial_edges"][pad].shape)
    junk["conformity_scores"][pad] = rng.uniform(0, 1, junk["conformity_scores"][pad].shape)
    for a, b in zip(ref, _run(m, junk)):
        torch.testing.assert_close(b, a, **TOL)
    # A visible row does matter (the module is not ignoring humans).
    moved = {k: v.copy() for k, v in obs.items()}
    moved["spatial_edges"][1, 0, 0, :] += 1.0
    out = _run(m, moved)
    assert not torch.allclose(out[0][1], ref[0][1]) and not torch.allclose(out[2][1], ref[2][1])
    torch.testing.assert_close(out[0][0], ref[0][0], **TOL)  # other batch rows untouched


def test_visible_rows_are_permutation_invariant():
    m = _module()
    rng = np.random.default_rng(1)
    obs = _obs(rng, [20, 5])
    ref = _run(m, obs)
    perm = {k: v.copy() for k, v in obs.items()}
    p20, p5 = rng.permutation(20), rng.permutation(5)
    for key in ("spatial_edges", "conformity_scores"):
        perm[key][0, 0] = obs[key][0, 0][p20]
        perm[key][1, 0, :5] = obs[key][1, 0][p5]
    for a, b in zip(ref, _run(m, perm)):
        torch.testing.assert_close(a, b, atol=1e-5, rtol=1e-5)


def test_zero_visible_humans_output_depends_only_on_robot():
    m = _module()
    rng = np.random.default_rng(2)
    obs = _obs(rng, [0, 0])
    obs["robot_node"][1] = obs["robot_node"][0]
    obs["temporal_edges"][1] = obs["temporal_edges"][0]
    obs["spatial_edges"][1] = 0.0  # different padding values in the empty env
    a = _run(m, obs)
    for t in a:
        torch.testing.assert_close(t[0], t[1], **TOL)


def test_sequence_training_matches_stepwise_inference():
    """forward_train on a (B, T) chunk equals T inference steps threading STATE_OUT -> STATE_IN."""
    m = _module()
    rng = np.random.default_rng(3)
    obs = _obs(rng, [3, 20], T=6)
    full = _run(m, obs)
    h = torch.zeros(2, m.gru_hidden)
    for t in range(6):
        step = {k: v[:, t : t + 1] for k, v in obs.items()}
        with torch.no_grad():
            out = m.forward_inference(
                {Columns.OBS: {k: torch.as_tensor(v) for k, v in step.items()}, Columns.STATE_IN: {"h": h}}
            )
        torch.testing.assert_close(out[Columns.ACTION_DIST_INPUTS][:, 0], full[0][:, t], atol=1e-5, rtol=1e-5)
        h = out[Columns.STATE_OUT]["h"]
    torch.testing.assert_close(h, full[3], atol=1e-5, rtol=1e-5)
    assert m.get_initial_state()["h"].shape == (128,)


def test_radii_flag_and_parameter_count():
    with_r, without = _module(), _module(use_radii=False)
    obs = _obs(np.random.default_rng(4), [4])
    changed = {k: v.copy() for k, v in obs.items()}
    changed["conformity_scores"][0, 0, :4] = 0.9
    # the radii move the GRU state and both critics beyond the tolerance (the policy head starts near 0)
    for before, after in list(zip(_run(with_r, obs), _run(with_r, changed)))[1:]:
        assert not torch.allclose(before, after, **TOL)
    for before, after in zip(_run(without, obs), _run(without, changed)):  # rl_no_aci ignores radii
        torch.testing.assert_close(after, before, **TOL)
    n = count_parameters(with_r)
    assert n["total"] == n["policy"] + n["cost_critic"] and n["cost_critic"] > 0
    assert n["total"] > count_parameters(without)["total"]
    # Fixed std 1 by default (seed), learnable on request.
    assert torch.equal(_run(with_r, obs)[0][..., 2:], torch.zeros(1, 1, 2))  # exact: a constant
    assert any(name == "log_std" for name, _ in _module(learn_log_std=True).named_parameters())


def test_bad_config_raises_value_error():
    with pytest.raises(ValueError, match="use_radii"):
        CrowdAttentionGRUModule(
            observation_space=_space(k=0), action_space=gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
        )
    with pytest.raises(ValueError, match="embed_dim"):
        _module(embed_dim=30, num_heads=4)
    with pytest.raises(ValueError, match="unknown crowd-module keys"):
        _module(gru_hiden=64)
    with pytest.raises(ValueError, match="cost_critic"):
        _module(cost_critic="twin")


def test_flat_observation_gives_the_same_outputs_as_dict():
    """obs_mode="flat" (the Dict keys in order: 10 + N_o(3K + 3) = 370 values) is split inside the module."""
    keys = ("robot_node", "temporal_edges", "spatial_edges", "conformity_scores", "visible_masks")
    keys += ("detected_human_num",)
    flat_space = gym.spaces.Box(-np.inf, np.inf, (10 + N_O * (3 * K + 3),), np.float32)
    torch.manual_seed(0)
    flat_m = CrowdAttentionGRUModule(
        observation_space=flat_space, action_space=gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
    )
    dict_m = _module()
    dict_m.load_state_dict(flat_m.state_dict())
    obs = _obs(np.random.default_rng(5), [0, 6, 20], T=2)
    flat = np.concatenate([obs[k].reshape(3, 2, -1) for k in keys], axis=-1)
    assert flat.shape == (3, 2, 370)
    h = torch.zeros(3, flat_m.gru_hidden)
    batch = {Columns.OBS: torch.as_tensor(flat), Columns.STATE_IN: {"h": h}}
    with torch.no_grad():
        out = flat_m.forward_train(batch)
        c = flat_m.compute_cost_values(batch)
    ref = _run(dict_m, obs)
    torch.testing.assert_close(out[Columns.ACTION_DIST_INPUTS], ref[0], **TOL)
    torch.testing.assert_close(c, ref[2], **TOL)
    with pytest.raises(ValueError, match="flat observation size"):
        CrowdAttentionGRUModule(
            observation_space=gym.spaces.Box(-1, 1, (371,), np.float32),
            action_space=gym.spaces.Box(-np.inf, np.inf, (2,), np.float32),
        )


@pytest.mark.parametrize("lq", [1, 20])
def test_fused_attention_matches_the_explicit_form_and_its_gradients(lq):
    from crowdgrid.policies.crowd_module import masked_attention, reference_masked_attention

    g = torch.Generator().manual_seed(0)
    n, lk, d = 64, 20, 32
    q = torch.randn(n, lq, d, generator=g, requires_grad=True)
    k = torch.randn(n, lk, d, generator=g, requires_grad=True)
    v = torch.randn(n, lk, d, generator=g, requires_grad=True)
    mask = torch.rand(n, lk, generator=g) < 0.4
    mask[:4] = False  # no visible key: output must be exactly 0, gradients finite
    mask[4:8] = True
    out = masked_attention(q, k, v, mask, 2)
    ref = reference_masked_attention(q, k, v, mask, 2)
    assert torch.allclose(out, ref, atol=1e-5), (out - ref).abs().max()
    assert torch.all(out[:4] == 0)
    grads = torch.autograd.grad(out.square().sum(), (q, k, v))
    ref_grads = torch.autograd.grad(ref.square().sum(), (q, k, v))
    for a, b in zip(grads, ref_grads):
        assert torch.isfinite(a).all()
        assert torch.allclose(a, b, atol=1e-4), (a - b).abs().max()


def test_zero_padded_training_steps_are_skipped_and_leave_real_steps_unchanged():
    """RLlib zero-pads training sequences after their last real step: the encoders must skip those rows
    (fewer rows through them) while outputs and gradients at real steps equal the unpadded sequences'."""
    m = _module()
    rng = np.random.default_rng(5)
    T, lens = 8, [8, 3, 5]
    obs = _obs(rng, [4, 20, 0], T=T)
    padded = {k: v.copy() for k, v in obs.items()}
    for b, n in enumerate(lens):
        for v in padded.values():
            v[b, n:] = 0.0
    seen: list[int] = []
    hook = m.encoder.register_forward_hook(lambda mod, args, out: seen.append(args[0].shape[0]))
    o = {k: torch.as_tensor(v) for k, v in padded.items()}
    out = m.forward_train({Columns.OBS: o, Columns.STATE_IN: {"h": torch.zeros(3, m.gru_hidden)}})
    hook.remove()
    assert seen == [sum(lens)]  # only the real rows went through the encoder
    cost = m.compute_cost_values({Columns.OBS: o})
    loss = sum(out[Columns.ACTION_DIST_INPUTS][b, :n].sum() + cost[b, :n].sum() for b, n in enumerate(lens))
    grads = torch.autograd.grad(loss, list(m.parameters()), allow_unused=True)
    ref_loss = 0.0
    for b, n in enumerate(lens):
        ob = {k: torch.as_tensor(v[b : b + 1, :n]) for k, v in obs.items()}
        ref = m.forward_train({Columns.OBS: ob, Columns.STATE_IN: {"h": torch.zeros(1, m.gru_hidden)}})
        torch.testing.assert_close(out[Columns.ACTION_DIST_INPUTS][b, :n], ref[Columns.ACTION_DIST_INPUTS][0])
        ref_cost = m.compute_cost_values({Columns.OBS: ob})
        torch.testing.assert_close(cost[b, :n], ref_cost[0])
        ref_loss = ref_loss + ref[Columns.ACTION_DIST_INPUTS].sum() + ref_cost.sum()
    ref_grads = torch.autograd.grad(ref_loss, list(m.parameters()), allow_unused=True)
    for g, r in zip(grads, ref_grads, strict=True):
        if r is None:
            assert g is None or not g.any()
        else:
            torch.testing.assert_close(g, r, atol=1e-5, rtol=1e-4)


def test_inference_without_a_time_axis_matches_the_single_step_batch():
    m = _module()
    obs = _obs(np.random.default_rng(6), [0, 1, 20], T=1)
    h = torch.randn(3, m.gru_hidden)
    with torch.no_grad():
        with_t = m.forward_inference(
            {Columns.OBS: {k: torch.as_tensor(v) for k, v in obs.items()}, Columns.STATE_IN: {"h": h}}
        )
        no_t = m.forward_inference(
            {Columns.OBS: {k: torch.as_tensor(v[:, 0]) for k, v in obs.items()}, Columns.STATE_IN: {"h": h}}
        )
        values = m.compute_values(
            {Columns.OBS: {k: torch.as_tensor(v[:, 0]) for k, v in obs.items()}, Columns.STATE_IN: {"h": h}}
        )
        costs = m.compute_cost_values({Columns.OBS: {k: torch.as_tensor(v[:, 0]) for k, v in obs.items()}})
    assert no_t[Columns.ACTION_DIST_INPUTS].shape == (3, 4)
    assert values.shape == (3,) and costs.shape == (3,)
    torch.testing.assert_close(no_t[Columns.ACTION_DIST_INPUTS], with_t[Columns.ACTION_DIST_INPUTS][:, 0])
    torch.testing.assert_close(no_t[Columns.STATE_OUT]["h"], with_t[Columns.STATE_OUT]["h"])


def test_exploration_and_inference_skip_mode_toggles_and_match_forward():
    m = _module()
    m.train()
    obs = _obs(np.random.default_rng(7), [2, 20], T=1)
    batch = {
        Columns.OBS: {k: torch.as_tensor(v) for k, v in obs.items()},
        Columns.STATE_IN: {"h": torch.zeros(2, 128)},
    }
    calls: list[bool] = []
    orig = torch.nn.Module.train
    torch.nn.Module.train = lambda self, mode=True: calls.append(mode) or orig(self, mode)
    try:
        explore = m.forward_exploration(batch)
        infer = m.forward_inference(batch)
    finally:
        torch.nn.Module.train = orig
    assert calls == [] and m.training  # no eval()/train() walk over the submodules
    assert not explore[Columns.ACTION_DIST_INPUTS].requires_grad  # still under no_grad
    with torch.no_grad():
        ref = m._forward(batch)
    for out in (explore, infer):
        torch.testing.assert_close(out[Columns.ACTION_DIST_INPUTS], ref[Columns.ACTION_DIST_INPUTS])
