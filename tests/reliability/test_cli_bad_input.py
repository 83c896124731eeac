"""Every ``crowdgrid`` subcommand against each bad input of the reliability issue: exit status 2, one line
``crowdgrid: error: …`` naming the problem, no traceback, no files left behind, and no Ray started.

Run in-process through :func:`crowdgrid.policies.cli.main` (the same code path as the script, without an
interpreter start per case); one case runs the real script to pin the process-level behaviour.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from crowdgrid.policies.cli import main

GRID = "crowdgrid/ConstructionSite-v0"
CROWD = "crowdgrid/CrowdNav-v0"

# (bad input, extra arguments, env, needle in the message)
BAD_SETS = [
    ("dt not a number", ["--set", "dt=abc"], CROWD, "dt"),
    ("dt too small", ["--set", "dt=1e-9"], CROWD, "dt"),
    ("dt too large", ["--set", "dt=1e6"], CROWD, "dt"),
    ("robot speed", ["--set", "robot_v_pref=1e9"], CROWD, "robot_v_pref"),
    ("sensor range 0", ["--set", "sensor_range=0"], CROWD, "sensor_range"),
    ("robot radius", ["--set", "robot_radius=100"], CROWD, "robot_radius"),
    ("egocentric beyond the grid", ["--set", "egocentric=1000"], GRID, "egocentric"),
    ("unknown field", ["--set", "no_such_field=1"], GRID, "no_such_field"),
    ("malformed --set", ["--set", "dt"], CROWD, "KEY=VALUE"),
]


def _cases():
    out = []
    for name, extra, env, needle in BAD_SETS:
        out.append(pytest.param(["train", env, "--preset", "tiny", *extra], needle, id=f"train-{name}"))
        baseline = "shortest-path" if env == GRID else "orca"
        out.append(
            pytest.param(["evaluate", baseline, env, "--episodes", "1", *extra], needle, id=f"eval-{name}")
        )
        out.append(pytest.param(["render", baseline, env, *extra], needle, id=f"render-{name}"))
    out += [
        pytest.param(["train", GRID, "--address", "auto"], "--address", id="train-address-auto"),
        pytest.param(["train", GRID, "--address", "127.0.0.1:1"], "--address", id="train-address-port"),
        pytest.param(
            ["sweep", GRID, "--param", "p_h=0,1", "--address", "auto"], "--address", id="sweep-address"
        ),
        pytest.param(
            ["ablate", GRID, "--address", "auto", "--output", "study"], "--address", id="ablate-address"
        ),
        pytest.param(["ablate", GRID, "--grid", "p_h=2", "--output", "study"], "p_h", id="ablate-range"),
        pytest.param(["train", GRID, "--checkpoint-seconds", "0"], "--checkpoint-seconds", id="train-ckpt-s"),
        pytest.param(["train", GRID, "--resume", "/no/such/run"], "--resume", id="train-resume-missing"),
        pytest.param(["train", "--preset", "tiny"], "env ID", id="train-no-env"),
        pytest.param(["evaluate", "nope-policy", GRID], "does not exist", id="eval-bad-policy"),
    ]
    return out


def _run(capsys, argv):
    code = main(argv)
    err = capsys.readouterr().err
    return code, err


def _assert_one_line(code, err, needle, expected=2):
    assert code == expected, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("crowdgrid: error:") and needle in lines[0], lines[0]
    assert "Traceback" not in err


@pytest.mark.parametrize("argv, needle", _cases())
def test_bad_input_is_one_line_exit_2_and_leaves_nothing(argv, needle, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # default outputs (runs/…, episode.gif) would land here
    monkeypatch.setenv("RAY_TMPDIR", str(tmp_path / "no-ray"))
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    out = tmp_path / "out"
    if argv[0] in ("train", "evaluate", "sweep"):
        argv = [*argv, "--output", str(out)]
    elif argv[0] == "render":
        argv = [*argv, "--output", str(out / "ep.gif")]
    code, err = _run(capsys, argv)
    _assert_one_line(code, err, needle)
    assert list(tmp_path.iterdir()) == [], "a refused call left files behind"
    assert "ray" not in sys.modules or not sys.modules["ray"].is_initialized()


@pytest.mark.parametrize(
    "argv",
    [
        ["train", GRID, "--preset", "tiny"],
        ["evaluate", "shortest-path", GRID, "--episodes", "1"],
        ["render", "shortest-path", GRID],
        ["sweep", GRID, "--param", "p_h=0,1"],
        ["ablate", GRID, "--grid", "p_h=0"],
    ],
    ids=["train", "evaluate", "render", "sweep", "ablate"],
)
def test_unwritable_output_is_refused_before_any_work(argv, capsys, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    target = blocker / "run"
    argv = [*argv, "--output", str(target / "ep.gif" if argv[0] == "render" else target)]
    code, err = _run(capsys, argv)
    _assert_one_line(code, err, "output")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file"]


def test_core_only_install_names_the_extra(capsys, monkeypatch, tmp_path):
    for name in ("ray", "torch"):
        monkeypatch.setitem(sys.modules, name, None)  # import fails, find_spec says absent
    monkeypatch.chdir(tmp_path)
    code, err = _run(capsys, ["train", GRID, "--preset", "tiny"])
    _assert_one_line(code, err, "crowdgrid[rllib]")
    code, err = _run(capsys, ["evaluate", "runs/x/checkpoints/final", GRID])
    assert code == 2 and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_resume_conflicts_are_refused(capsys, tmp_path):
    from crowdgrid.policies import runs

    run = tmp_path / "run"
    run.mkdir()
    runs.write_run(run, {"env_id": GRID, "algo": "ppo-lag", "preset": "tiny", "seed": 3, "env_config": {}})
    for argv, needle in [
        (["train", "--resume", str(run), "--algo", "ppo"], "--algo"),
        (["train", "--resume", str(run), "--seed", "1"], "--seed"),
        (["train", "--resume", str(run), "--preset", "grid"], "--preset"),
        (["train", "--resume", str(run), "--set", "p_h=0.5"], "--set"),
        (["train", "--resume", str(run), "--output", str(tmp_path / "other")], "--output"),
        (["train", "crowdgrid/ConstructionSiteObstacle-v0", "--resume", str(run)], "env ID"),
    ]:
        code, err = _run(capsys, argv)
        _assert_one_line(code, err, needle)
    assert sorted(p.name for p in run.iterdir()) == ["run.json"]


def test_an_existing_run_is_not_overwritten(capsys, tmp_path):
    from crowdgrid.policies import runs

    runs.write_run(tmp_path, {"env_id": GRID, "algo": "ppo", "preset": "tiny", "seed": 0})
    code, err = _run(capsys, ["train", GRID, "--output", str(tmp_path)])
    _assert_one_line(code, err, "--resume")


def test_the_script_prints_one_line_and_debug_shows_the_traceback(tmp_path):
    argv = [sys.executable, "-m", "crowdgrid.policies.cli", "render", "orca", CROWD, "--set", "dt=abc"]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "Traceback" not in proc.stderr and "dt" in proc.stderr
    proc = subprocess.run([*argv, "--debug"], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert proc.returncode != 0 and "Traceback" in proc.stderr
    assert list(tmp_path.iterdir()) == []
