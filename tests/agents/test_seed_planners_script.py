"""examples/crowd_seed_planners.py (a tiny run's table, ``--robot-visible`` reaching the env) and
examples/dense_crowd_study.py (a tiny sweep, its stored evaluations, resuming from them)."""

from __future__ import annotations

import json

import pytest


@pytest.fixture(scope="module")
def script(load_example):
    return load_example("crowd_seed_planners")


@pytest.fixture(scope="module")
def study(load_example):
    return load_example("dense_crowd_study")


def test_tiny_run_writes_the_table(script, tmp_path):
    script.main(["--planners", "dwa", "--episodes", "2", "--seeds", "0", "--settings", "default",
                 "--out", str(tmp_path)])  # fmt: skip
    lines = (tmp_path / "planners.md").read_text().splitlines()
    assert lines[0].startswith("| setting | method | episodes | SR | CR | TR |")
    assert len(lines) == 3 and lines[2].startswith("| in-dist. | dwa | 2 |")


def test_robot_visible_reaches_the_env_and_drops_the_paper_row(script, tmp_path, monkeypatch):
    seen = []
    real = script.evaluate

    def spy(env_id, policy, episodes, seeds, **kwargs):
        seen.append(kwargs.get("robot_visible", False))
        return real(env_id, policy, episodes, seeds, **kwargs)

    monkeypatch.setattr(script, "evaluate", spy)
    argv = ["--planners", "dwa", "mpc", "--episodes", "1", "--seeds", "0", "--settings", "default"]
    script.main([*argv, "--out", str(tmp_path / "hidden")])
    script.main([*argv, "--robot-visible", "--out", str(tmp_path / "visible")])
    assert seen == [False, False, True, True]
    hidden = (tmp_path / "hidden" / "planners.md").read_text()
    visible = (tmp_path / "visible" / "planners.md").read_text()
    assert "MPC (paper)" in hidden and "MPC (paper)" not in visible  # the paper hides the robot
    assert visible.count("in-dist., robot visible") == 2


def test_tiny_sweep_stores_each_evaluation_and_resumes_from_it(study, tmp_path, monkeypatch):
    pytest.importorskip("matplotlib")
    argv = ["--planners", "dwa", "--densities", "0.2", "0.4", "--episodes", "2", "--out", str(tmp_path)]
    study.main(argv)
    table = (tmp_path / "dense_study.md").read_text()
    assert (tmp_path / "dense_study.png").stat().st_size > 0
    csv = (tmp_path / "dense_study.csv").read_text().splitlines()
    assert csv[0].startswith("method,density,episodes,unsafe,unsafe_low,unsafe_high,unsafe_steps,")
    assert len(csv) == 3
    stored = json.loads(study.stored_path(tmp_path, "dwa", 0.4).read_text())
    assert stored["episodes"] == 2 and stored["seeds"] == [0] and len(stored["records"]) == 2
    assert all(r["emergency_steps"] is not None for r in stored["records"])

    # a rerun loads both evaluations instead of running them: same table, no evaluate call
    def refuse(*args, **kwargs):
        raise AssertionError("a stored evaluation was run again")

    monkeypatch.setattr(study, "evaluate", refuse)
    study.main(argv)
    assert (tmp_path / "dense_study.md").read_text() == table

    # another episode count is not what is stored: it is evaluated again
    with pytest.raises(AssertionError, match="run again"):
        study.main([*argv[:-4], "--episodes", "3", "--out", str(tmp_path)])


def test_method_episodes_overrides_one_method_and_rejects_bad_counts(study, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    study.main(["--planners", "dwa", "lbsgd", "--densities", "0.3", "--episodes", "2",
                "--method-episodes", "dwa=1", "--out", str(tmp_path)])  # fmt: skip
    assert json.loads(study.stored_path(tmp_path, "dwa", 0.3).read_text())["episodes"] == 1
    assert json.loads(study.stored_path(tmp_path, "lbsgd", 0.3).read_text())["episodes"] == 2
    for bad in ("dwa", "dwa=0", "dwa=x"):
        with pytest.raises(SystemExit) as exit_info:
            study.main(["--planners", "dwa", "--method-episodes", bad, "--out", str(tmp_path / "bad")])
        assert exit_info.value.code == 2
        assert "--method-episodes" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()


def test_dense_plot_accepts_bounds_a_rounding_error_inside_the_mean(study, tmp_path):
    pytest.importorskip("matplotlib")
    from crowdgrid.envs.stats import Estimate

    # what a Wilson interval at 100 % can give: the upper bound a rounding error below the mean
    edge = Estimate(100.0, 94.0, 99.99999999999999, 100)
    row = {"method": "x", "unsafe": edge, "unsafe_steps": edge, "CR": Estimate(0.0, 1e-17, 3.7, 100),
           "NT": Estimate(50.0, 50.0, 50.0, 0)}  # fmt: skip
    study.plot([{**row, "density": "0.10"}, {**row, "density": "0.20"}], tmp_path / "p.png")
    assert (tmp_path / "p.png").stat().st_size > 0
