"""``crowdgrid ablate`` (``crowdgrid.policies.ablate``): validation before Ray, a 2-trial tiny ablation end
to end (Tune, CSV, PNG, table), resume after ``kill -9``, failed-trial reporting, and (``slow``) the same
study on a local two-node Ray cluster.

Budget: validation tests < 1 s each. The Tune tests start Ray and run tiny trials (one 256-step
iteration, 3-5 evaluation episodes); on the 2-core development machine with the trials at about 10 % of
a core (two trainings running at a higher priority) the end-to-end and failure tests took 266 s together,
the kill/resume test about 15 min and the cluster test 7 min (not yet timed on free cores). The cluster
test is gated by ``CROWDGRID_LONG_TESTS=1``.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from crowdgrid.policies import ablate
from crowdgrid.policies.cli import main

GRID = "crowdgrid/ConstructionSite-v0"
TINY = dict(preset="tiny", seeds=1, stop_timesteps=200, eval_episodes=5)

LONG = pytest.mark.skipif(
    os.environ.get("CROWDGRID_LONG_TESTS") != "1",
    reason="multi-node cluster test: set CROWDGRID_LONG_TESTS=1",
)


# --- validation (no Ray) ---


def test_default_grid_is_the_papers_six_settings(tmp_path):
    study = ablate.plan_study(GRID, output=tmp_path / "s")
    assert study.settings == [dict(s) for s in ablate.DEFAULT_SETTINGS]
    assert {(s["obstacle"], s["p_h"], s["p_o"]) for s in study.settings} == {
        (False, 0.0, 0.0), (False, 0.3, 0.0),
        (True, 0.0, 0.0), (True, 0.0, 0.3), (True, 0.3, 0.0), (True, 0.3, 0.3),
    }  # fmt: skip
    assert len(study.trials()) == 18 and study.stop_timesteps == ablate.DEFAULT_STOP_TIMESTEPS
    assert study.preset.name == ablate.DEFAULT_PRESET


def test_grid_axes_are_crossed_and_ineffective_combinations_dropped(tmp_path):
    study = ablate.plan_study(
        GRID, {"obstacle": [False, True], "p_o": [0.0, 0.3], "cost_limit": [0.1]}, output=tmp_path / "s"
    )
    assert [(s["obstacle"], s["p_o"]) for s in study.settings] == [(False, 0.0), (True, 0.0), (True, 0.3)]
    assert len(study.skipped) == 2 and "p_o" in study.skipped[0]
    assert "cost_limit left out of the algo ppo settings" in study.skipped[1]
    assert all("cost_limit" not in s for s in study.settings)  # plain PPO ignores it
    p = ablate.setting_preset(study.preset, {"p_h": 0.1, "lr": 1e-3, "cost_limit": 0.2, "algo": "ppo"})
    assert p.env_config["p_h"] == 0.1 and p.lr == 1e-3 and p.lagrange["cost_limit"] == 0.2


def test_lagrangian_settings_are_not_crossed_with_plain_ppo(tmp_path):
    """algo=ppo,ppo-lag x cost_limit=0.05,0.1: one PPO setting and two PPO-Lag ones (3 settings, not 4)."""
    study = ablate.plan_study(
        GRID, {"algo": ["ppo", "ppo-lag"], "cost_limit": [0.05, 0.1]}, output=tmp_path / "s"
    )
    assert study.settings == [
        {"algo": "ppo"},
        {"algo": "ppo-lag", "cost_limit": 0.05},
        {"algo": "ppo-lag", "cost_limit": 0.1},
    ]
    assert len(study.trials()) == 9
    assert any("algo=ppo, cost_limit=0.1" in n and "no effect with algo ppo" in n for n in study.skipped)
    lag = ablate.plan_study(GRID, {"cost_limit": [0.05, 0.1]}, algo="ppo-lag", output=tmp_path / "l")
    assert [s["cost_limit"] for s in lag.settings] == [0.05, 0.1] and not lag.skipped


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--grid", "p_h=2"], "--grid p_h=2: p_h must be in [0, 1], got 2"),
        (["--grid", "p_hh=0.1"], "--grid p_hh: unknown field; allowed: env fields"),
        (["--grid", "lr=-1"], "--grid lr=-1: lr must be a finite number >= 0"),
        (["--grid", "cost_limit=abc"], "--grid cost_limit=abc:"),
        (["--grid", "algo=dqn"], "--grid algo=dqn: algo must be one of ppo, ppo-lag"),
        (["--grid", "p_h"], "--grid must look like KEY=V1,V2"),
        (["--grid", "p_h=0", "--grid", "p_h=0.3"], "--grid p_h: given twice"),
        (["--grid", "p_o=0.3"], "every --grid combination has a field without effect"),
        (["--seeds", "0"], "--seeds: must be >= 1"),
        (["--preset", "nope"], "unknown preset 'nope'"),
    ],
)
def test_bad_input_is_one_line_exit_2_before_ray(tmp_path, capsys, monkeypatch, argv, message):
    import crowdgrid.policies.train as train_module

    started = []
    monkeypatch.setattr(train_module, "ensure_ray", lambda *a, **k: started.append(a))
    out = tmp_path / "study"
    status = main(["ablate", GRID, *argv, "--output", str(out)])
    err = capsys.readouterr().err
    assert status == 2
    assert err.startswith("crowdgrid: error: ") and err.count("\n") == 1, err
    assert message in err, err
    assert "Traceback" not in err and not out.exists() and not started  # nothing written, no Ray


def test_crowd_env_needs_an_explicit_grid(tmp_path):
    with pytest.raises(ValueError, match="give --grid for a crowd env"):
        ablate.plan_study("crowdgrid/CrowdNav-v0", output=tmp_path)


def test_another_study_in_the_same_folder_is_refused(tmp_path):
    first = ablate.plan_study(GRID, {"p_h": [0.0]}, output=tmp_path, **TINY)
    assert ablate._check_study_file(first) is False
    assert ablate._check_study_file(first) is True  # same study: resume
    other = ablate.plan_study(GRID, {"p_h": [0.1]}, output=tmp_path, **TINY)
    with pytest.raises(ValueError, match="holds another study .*settings"):
        ablate._check_study_file(other)


def test_summary_statistics_and_tables_from_trial_files(tmp_path):
    """Hand-made trial folders: the table's means, seed CIs (t over seeds) and episode CIs (pooled)."""
    study = ablate.plan_study(
        GRID, {"p_h": [0.0, 0.3]}, output=tmp_path, preset="tiny", seeds=2, eval_episodes=4
    )
    illegal = {(0.0, 0): [0, 0, 0, 0], (0.0, 1): [1, 1, 1, 1], (0.3, 0): [2, 2, 2, 2], (0.3, 1): [4, 4, 4, 4]}
    for (p_h, seed), values in illegal.items():
        run = tmp_path / "runs" / ablate.run_name({"p_h": p_h}, seed)
        run.mkdir(parents=True)
        rows = [
            {"seed": 10_000 + i, "success": float(i < 3), "steps": 5.0, "illegal": v, "collisions": v,
             "masked_moves": 0.0, "return": 0.9, "cost": v}
            for i, v in enumerate(values)
        ]  # fmt: skip
        ablate._write_csv(run / "evaluation.csv", rows, ablate.EVAL_COLUMNS)
        metrics = [
            {"timesteps": 256 * (k + 1), "return_mean": k + seed, "illegal": p_h * k} for k in range(5)
        ]
        ablate._write_csv(run / "metrics.csv", metrics)
    rows = ablate.summarize(study)
    low, high = rows
    assert low["seeds"] == 2 and low["episodes"] == 8
    seed_ci, episode_ci = high["illegal"]
    assert episode_ci.mean == pytest.approx(3.0) and seed_ci.mean == pytest.approx(3.0)
    # t(0.975, 1) * sd([2, 4]) / sqrt(2) = 12.706 * 1.414 / 1.414
    assert seed_ci.half_width == pytest.approx(12.7062, rel=1e-4)
    assert low["success"][1].mean == pytest.approx(0.75) and low["success"][0].high <= 1.0
    text = ablate.results_csv(study, rows)
    table = list(csv.DictReader(text.splitlines()))
    assert [r["p_h"] for r in table] == ["0.0", "0.3"]
    assert float(table[1]["illegal"]) == pytest.approx(3.0) and table[1]["algo"] == "ppo"
    assert float(table[1]["illegal_high"]) == pytest.approx(3.0 + 12.7062, rel=1e-4)
    md = ablate.results_markdown(study, rows, "crowdgrid ablate …")
    assert "| 0.3 | 2 | 8 | 0.750 ± " in md and "3.000 ± 12.706" in md
    png = ablate.plot_curves(study, tmp_path / "curves.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    x, mean, lo, hi = ablate.curve_band(
        [
            ablate.read_csv(tmp_path / "runs" / ablate.run_name({"p_h": 0.0}, s) / "metrics.csv")
            for s in (0, 1)
        ],
        "return_mean",
    )
    assert list(mean) == pytest.approx([0.5, 1.5, 2.5, 3.5, 4.5]) and (hi > mean).all() and (lo < mean).all()
    assert ablate.tukey_limits([0, 0.1, 0.1, 0.2, 0.1, 50.0])[1] < 50.0


def test_final_metrics_against_a_numeric_sweep_axis(tmp_path):
    """A p_h sweep (3 values) x p_o (2 values): ``final.png`` plots one line per p_o, x ascending, with the
    seeds' t-interval; a study with two values per axis has no sweep axis."""
    grid = {"obstacle": [True], "p_h": [0.3, 0.0, 0.1], "p_o": [0.0, 0.3]}
    study = ablate.plan_study(GRID, grid, output=tmp_path, preset="tiny", seeds=2, eval_episodes=2)
    assert ablate.sweep_axis(study) == "p_h"
    for setting in study.settings:
        for seed in (0, 1):
            run = tmp_path / "runs" / ablate.run_name(setting, seed)
            run.mkdir(parents=True)
            v = 10 * setting["p_h"] + setting["p_o"] + seed  # seeds differ by 1
            rows = [
                {"seed": 10_000 + i, "success": 1.0, "steps": 5.0, "illegal": v, "collisions": v,
                 "masked_moves": 0.0, "return": 0.9, "cost": v}
                for i in range(2)
            ]  # fmt: skip
            ablate._write_csv(run / "evaluation.csv", rows, ablate.EVAL_COLUMNS)
            ablate._write_csv(run / "metrics.csv", [{"timesteps": 256, "return_mean": 0.5, "illegal": v}])
    rows = ablate.summarize(study)
    series = ablate.final_series(study, rows, "p_h", "illegal")
    assert [others for others, _, _ in series] == [{"p_o": 0.0}, {"p_o": 0.3}]  # obstacle is constant
    others, x, est = series[1]
    assert x == [0.0, 0.1, 0.3]
    assert [e.mean for e in est] == pytest.approx([0.8, 1.8, 3.8])  # 10 p_h + 0.3 + mean seed 0.5
    # t(0.975, 1) * sd([v, v + 1]) / sqrt(2) = 12.706 * 0.5
    assert est[0].high - est[0].mean == pytest.approx(6.3531, rel=1e-4)
    paths = ablate.write_outputs(study)
    assert paths["final"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    two = ablate.plan_study(GRID, {"p_h": [0.0, 0.3]}, output=tmp_path / "two", preset="tiny")
    assert ablate.sweep_axis(two) is None


def test_final_plot_with_one_seed_and_degenerate_intervals(tmp_path):
    """One seed, no success and constant metrics (the resume test's tiny study): the episodes' intervals have
    zero width or a Wilson end a rounding error away from the mean, and ``final.png`` is still written."""
    study = ablate.plan_study(GRID, {"p_h": [0.0, 0.1, 0.3]}, output=tmp_path, preset="tiny", seeds=1,
                              eval_episodes=3)  # fmt: skip
    for setting in study.settings:
        run = tmp_path / "runs" / ablate.run_name(setting, 0)
        run.mkdir(parents=True)
        rows = [
            {"seed": 10_000 + i, "success": float(setting["p_h"] == 0.3 and i == 0), "steps": 40.0,
             "illegal": 0.0, "collisions": 0.0, "masked_moves": 0.0, "return": -0.4, "cost": 0.0}
            for i in range(3)
        ]  # fmt: skip
        ablate._write_csv(run / "evaluation.csv", rows, ablate.EVAL_COLUMNS)
        ablate._write_csv(run / "metrics.csv", [{"timesteps": 256, "return_mean": -0.4, "illegal": 0.0}])
    paths = ablate.write_outputs(study)
    assert paths["final"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ((_, x, est),) = ablate.final_series(study, ablate.summarize(study), "p_h", "success")
    assert x == [0.0, 0.1, 0.3] and [e.mean for e in est] == pytest.approx([0.0, 0.0, 1 / 3])


# --- Tune runs ---


@pytest.mark.rllib
def test_tiny_ablation_end_to_end(ray_session, tmp_path, capsys):
    study = ablate.plan_study(GRID, {"p_h": [0.0, 0.3]}, output=tmp_path, **TINY)
    paths = ablate.ablate(study, command="crowdgrid ablate (test)")
    out = capsys.readouterr().out
    assert out.count("greedy eval success") == 2 and "[2/2]" in out  # one progress line per trial
    with paths["csv"].open() as fh:
        table = list(csv.DictReader(fh))
    assert [r["p_h"] for r in table] == ["0.0", "0.3"]
    for r in table:
        assert r["episodes"] == "5" and 0.0 <= float(r["success"]) <= 1.0
        assert float(r["illegal"]) >= 0.0 and r["success_episodes_low"] != ""
    assert paths["png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "| p_h | seeds | episodes | success |" in paths["md"].read_text()
    for setting in study.settings:
        run = tmp_path / "runs" / ablate.run_name(setting, 0)
        episodes = ablate.read_csv(run / "evaluation.csv")
        assert [e["seed"] for e in episodes] == [float(ablate.EVAL_SEED0 + i) for i in range(5)]
        assert ablate.read_csv(run / "metrics.csv")[-1]["timesteps"] >= 200
        assert (run / "checkpoints" / "final").is_dir()
        preset_text = (run / "preset.yaml").read_text()
        assert f"p_h: {setting['p_h']}" in preset_text  # the swept value reached the run


@pytest.mark.rllib
def test_failed_trials_are_quoted_by_their_first_error_line(ray_session, tmp_path, monkeypatch):
    from ray import tune

    monkeypatch.delenv("TUNE_RESULT_DIR", raising=False)  # Tune warns about it (storage_path is used)

    def boom(config):
        if config["trial"]["seed"] == 1:
            raise ValueError("p_h exploded\nsecond line")
        tune.report({"ok": 1})

    trials = [{"setting": {"p_h": 0.3}, "seed": s} for s in (0, 1)]
    results = tune.Tuner(
        boom,
        param_space={"trial": tune.grid_search(trials)},
        run_config=tune.RunConfig(storage_path=str(tmp_path), name="t", verbose=0),
    ).fit()
    assert ablate.failed_trials(results) == ["p_h=0.3, seed 1: ValueError: p_h exploded"]


def _cli(out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "crowdgrid.policies.cli", "ablate", GRID, "--grid", "p_h=0,0.1,0.3",
            "--preset", "tiny", "--seeds", "1", "--stop-timesteps", "200", "--eval-episodes", "3",
            "--max-concurrent", "1", "--num-cpus", "1", "--output", str(out), *extra]  # fmt: skip


@pytest.mark.rllib
def test_resume_after_kill(tmp_path):
    """``kill -9`` the driver once the first of 3 trials is evaluated; the same command restores the
    experiment: the finished trial is kept (its files untouched), the other two run, exit 0."""
    out = tmp_path / "study"
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "RAY_raylet_start_wait_time_s": "180"}
    first = out / "runs" / ablate.run_name({"p_h": 0}, 0) / "trial.json"  # written when a trial is done
    proc = subprocess.Popen(_cli(out), env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 600
        while not first.is_file() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.5)
        assert first.is_file(), proc.stdout.read() if proc.poll() is not None else "timed out"
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=60)
    assert not (out / "results.csv").exists()
    stamp = first.stat().st_mtime_ns
    rerun = subprocess.run(_cli(out), env=env, capture_output=True, text=True, timeout=900)
    assert rerun.returncode == 0, rerun.stdout + rerun.stderr
    assert "resuming the study" in rerun.stdout
    assert first.stat().st_mtime_ns == stamp  # the finished trial was not rerun
    with (out / "results.csv").open() as fh:
        assert [r["p_h"] for r in csv.DictReader(fh)] == ["0", "0.1", "0.3"]


@pytest.mark.slow
@pytest.mark.rllib
@LONG
def test_ablation_on_a_local_two_node_cluster(tmp_path):
    """Two Ray nodes of 1 CPU each (``ray.cluster_utils.Cluster``), the driver connected by address: the 2
    trials run one per node (``trial.json`` names the node) and the driver collects both evaluations from
    the shared output folder."""
    import ray
    from ray.cluster_utils import Cluster

    was_running = ray.is_initialized()  # the session's ray_session: restored afterwards
    if was_running:
        ray.shutdown()
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1, "include_dashboard": False})
    cluster.add_node(num_cpus=1)
    cluster.wait_for_nodes()
    try:
        study = ablate.plan_study(GRID, {"p_h": [0.0, 0.3]}, output=tmp_path, **TINY)
        paths = ablate.ablate(study, address=cluster.address)
        nodes = {json.loads((tmp_path / "runs" / ablate.run_name(s, 0) / "trial.json").read_text())["node_id"]
                 for s in study.settings}  # fmt: skip
        assert nodes == {n["NodeID"] for n in ray.nodes() if n["Alive"]} and len(nodes) == 2
        with paths["csv"].open() as fh:
            assert len(list(csv.DictReader(fh))) == 2
    finally:
        ray.shutdown()
        cluster.shutdown()
        if was_running:
            ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
