"""The learned predictor: shipped weights, numpy inference without torch, acceptance vs CV."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from crowdgrid.envs import learned_predictor as lp
from crowdgrid.envs.prediction import ConstantVelocity
from crowdgrid.policies import predictor_training as pt


def test_weights_shipped_small_and_under_100k_parameters():
    assert lp.DEFAULT_WEIGHTS.exists()
    assert lp.DEFAULT_WEIGHTS.stat().st_size <= 2 * 1024 * 1024
    params = lp.LearnedPredictor().params
    assert sum(v.size for v in params.values()) <= 100_000


def test_beats_cv_on_held_out_rollouts():
    """Acceptance: ADE and FDE (k = 5) below CV's on held-out in-distribution ORCA rollouts
    (a simulator seed never used in training), 20,000 windows."""
    data = pt.generate_windows("default", 20_000, seed=987_654)
    params = lp.LearnedPredictor().params
    res = pt.evaluate(params, data)
    print("held-out default:", res)
    assert res["ade"] < res["cv_ade"] and res["fde"] < res["cv_fde"], res


def test_pipeline_inference_batched_and_padding():
    """Batched over (env, human); padded histories; the N humans of one scene attend to each other."""
    rng = np.random.default_rng(0)
    pred = lp.LearnedPredictor()
    hist = np.cumsum(rng.normal(0, 0.2, size=(3, 6, 5, 2)), axis=2)
    mask = np.ones((3, 6, 5), bool)
    mask[0, 0, :3] = False  # new human: only t-1, t observed
    mask[1, 2, :4] = False  # only t observed
    out = pred.predict_batch(hist, mask)
    assert out.shape == (3, 6, 5, 2) and np.all(np.isfinite(out))
    np.testing.assert_allclose(pred.predict(hist[2], mask[2]), out[2], atol=1e-12)
    # padding: hidden entries do not matter
    hist2 = hist.copy()
    hist2[0, 0, :3] = 1e3
    np.testing.assert_allclose(pred.predict_batch(hist2, mask), out, atol=1e-9)
    # a far-away scene member (> 5 m) does not change the others' predictions
    far = hist.copy()
    far[2, 5] += 100.0
    farther = hist.copy()
    farther[2, 5] += 200.0
    np.testing.assert_allclose(pred.predict_batch(far, mask)[2, :5], pred.predict_batch(farther, mask)[2, :5])
    # degenerate: everyone at the same point, zero velocity
    same = pred.predict_batch(np.zeros((1, 4, 5, 2)), np.ones((1, 4, 5), bool))
    assert np.all(np.isfinite(same))
    cv = ConstantVelocity().predict(hist, mask)
    assert np.mean(np.linalg.norm(out - cv, axis=-1)) < 0.5  # a residual over CV, not a different world
    with pytest.raises(ValueError, match="horizon"):
        lp.LearnedPredictor(horizon=3)


def test_torch_parity_when_available():
    torch = pytest.importorskip("torch")
    params = lp.LearnedPredictor().params
    model = pt.make_model()
    model.load_state_dict({k: torch.as_tensor(v, dtype=torch.float32) for k, v in params.items()})
    data = pt.generate_windows("default", 2000, seed=5)
    with torch.no_grad():
        tout = model(*(torch.as_tensor(data[k]) for k in ("ego", "nb", "nmask", "cv"))).numpy()
    nout = lp.forward_numpy(params, data["ego"].astype(float), data["nb"].astype(float), data["nmask"],
                            data["cv"].astype(float))  # fmt: skip
    np.testing.assert_allclose(tout, nout, atol=1e-4)


def test_runs_without_torch():
    """Without torch the env's learned path still runs (numpy inference); training names the extra."""
    code = textwrap.dedent(
        """
        import sys
        sys.modules["torch"] = None  # any `import torch` now raises ImportError
        import numpy as np
        from crowdgrid.envs.uncertainty import UncertaintyPipeline
        pipe = UncertaintyPipeline(predictor="learned")
        u = pipe.allocate(2, 4)
        rng = np.random.default_rng(0)
        pipe.reset(u, rng)
        pos = rng.normal(size=(2, 4, 2))
        for _ in range(7):
            pos = pos + 0.2
            pipe.observe(u, pos, np.ones((2, 4), bool), rng)
        assert np.isfinite(u.predictions).all() and u.score_valid.all()
        from crowdgrid.policies import predictor_training as pt
        try:
            pt.make_model()
        except ImportError as e:
            assert "crowdgrid[rllib]" in str(e), e
            print("OK")
        """
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "OK" in out.stdout


def test_sparse_inference_equals_dense_reference():
    """The run-time path (neighbour MLP on unmasked pairs only, float32) equals the dense float64 forward."""
    rng = np.random.default_rng(1)
    pred = lp.LearnedPredictor()
    hist = np.cumsum(rng.normal(0, 0.2, size=(4, 20, 5, 2)), axis=2) + rng.uniform(-6, 6, (4, 20, 1, 2))
    mask = rng.random((4, 20, 5)) < 0.85
    ego, nb, nmask, cv = lp.build_inputs(hist, mask)
    assert nmask.any() and not nmask.all()
    dense = lp.forward_numpy(pred.params, ego, nb, nmask, cv)
    sparse = lp.forward_sparse(pred.params32, ego, nb, nmask, cv)
    np.testing.assert_allclose(sparse, dense, atol=1e-5)


def test_train_predictor_command_tiny_run(tmp_path, capsys):
    """``crowdgrid train-predictor`` end to end, tiny budget: loadable weights, ADE/FDE vs CV printed."""
    pytest.importorskip("torch")
    out = tmp_path / "w.npz"
    argv = [
        "--windows",
        "3000",
        "--ood-windows",
        "1000",
        "--epochs",
        "1",
        "--seed",
        "3",
        "--output",
        str(out),
    ]
    assert pt.main(argv) == 0
    printed = capsys.readouterr().out
    assert "cv_ade" in printed and "social_force" in printed and "rushing" in printed
    pred = lp.LearnedPredictor(weights=out)
    y = pred.predict(np.cumsum(np.full((3, 5, 2), 0.1), axis=1), np.ones((3, 5), bool))
    assert y.shape == (3, 5, 2) and np.all(np.isfinite(y))
    with pytest.raises(ValueError, match="windows"):
        pt.main(["--windows", "10", "--output", str(out)])
