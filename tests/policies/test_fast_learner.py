"""Fused gradient post-processing (policies/fast_learner.py) against RLlib's per-tensor functions."""

from __future__ import annotations

import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("ray.rllib")

from ray.rllib.utils.torch_utils import clip_gradients  # noqa: E402

from crowdgrid.policies.fast_learner import adam, fused_clip_gradients  # noqa: E402

pytestmark = pytest.mark.rllib


def _grads(scale: float, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    shapes = [(3, 4), (4,), (7, 2, 2), (1,)]
    return {f"p{i}": scale * torch.randn(s, generator=g) for i, s in enumerate(shapes)}


@pytest.mark.parametrize("scale", [1e-3, 1.0, 50.0])
def test_global_norm_clip_equals_rllibs(scale):
    a, b = _grads(scale), _grads(scale)
    na = clip_gradients(a, grad_clip=0.5, grad_clip_by="global_norm")
    nb = fused_clip_gradients(b, grad_clip=0.5, grad_clip_by="global_norm")
    torch.testing.assert_close(nb, na)
    for k in a:
        torch.testing.assert_close(b[k], a[k])
    total = torch.sqrt(sum((v**2).sum() for v in b.values()))
    assert float(total) <= 0.5 + 1e-5  # clipped (or already below the limit)


def test_inf_gradient_norm_is_bounded_like_rllib():
    a, b = _grads(1.0), _grads(1.0)
    a["p1"][0] = b["p1"][0] = float("inf")
    na = clip_gradients(a, grad_clip=0.5, grad_clip_by="global_norm")
    nb = fused_clip_gradients(b, grad_clip=0.5, grad_clip_by="global_norm")
    assert torch.isfinite(nb) and float(nb) == pytest.approx(float(na))


@pytest.mark.parametrize("mode", ["value", "norm"])
def test_other_modes_delegate_to_rllib(mode):
    a, b = _grads(3.0), _grads(3.0)
    clip_gradients(a, grad_clip=0.5, grad_clip_by=mode)
    fused_clip_gradients(b, grad_clip=0.5, grad_clip_by=mode)
    for k in a:
        torch.testing.assert_close(b[k], a[k])


def test_multi_tensor_adam_matches_single_tensor_adam():
    torch.manual_seed(0)
    p1 = [torch.nn.Parameter(torch.randn(5, 3)), torch.nn.Parameter(torch.randn(3))]
    p2 = [torch.nn.Parameter(p.detach().clone()) for p in p1]
    o1, o2 = torch.optim.Adam(p1, lr=1e-2, foreach=False), adam(p2)
    for g in o2.param_groups:
        g["lr"] = 1e-2
    for step in range(5):
        for a, b in zip(p1, p2, strict=True):
            grad = torch.randn_like(a, generator=torch.Generator().manual_seed(step))
            a.grad, b.grad = grad.clone(), grad.clone()
        o1.step()
        o2.step()
    for a, b in zip(p1, p2, strict=True):
        torch.testing.assert_close(a, b)


def test_apply_gradients_steps_once_and_falls_back_to_rllib_on_non_finite_grads():
    from types import SimpleNamespace

    from crowdgrid.policies.fast_learner import FusedGradientsMixin

    class Base:
        fallbacks = 0

        def apply_gradients(self, gradients_dict):
            Base.fallbacks += 1

    class Learner(FusedGradientsMixin, Base):
        def __init__(self):
            self._grad_scalers = self._lr_scheduler_classes = None
            self.config = SimpleNamespace(torch_skip_nan_gradients=False)
            self.p = torch.nn.Parameter(torch.ones(3))
            self._params = {"p": self.p}
            self.opt = torch.optim.SGD([self.p], lr=0.5)
            self._module_optimizers = {"m": ["default"]}

        def get_optimizer(self, module_id, name):
            return self.opt

    learner = Learner()
    learner.apply_gradients({"p": torch.ones(3)})
    torch.testing.assert_close(learner.p.detach(), torch.full((3,), 0.5))
    assert Base.fallbacks == 0
    learner.apply_gradients({"p": torch.tensor([1.0, float("nan"), 0.0])})
    assert Base.fallbacks == 1  # RLlib's path warns, zeroes NaNs or skips
    torch.testing.assert_close(learner.p.detach(), torch.full((3,), 0.5))
