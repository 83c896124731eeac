"""Run directories without Ray: atomic checkpoints, the newest complete one, pruning, metrics continuation."""

from __future__ import annotations

import csv
import json

import pytest

from crowdgrid.policies import runs

COLUMNS = ["iteration", "timesteps", "return_mean"]


def _fake_save(files: dict[str, bytes]):
    def save(path: str) -> None:
        from pathlib import Path

        root = Path(path)
        root.mkdir(parents=True)
        for name, data in files.items():
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            (root / name).write_bytes(data)

    return save


FILES = {
    "rllib_checkpoint.json": b"{}",
    "class_and_ctor_args.pkl": b"x" * 10,
    "learner_group/state.pkl": b"y" * 99,
}


def test_checkpoints_are_marked_and_the_newest_complete_one_is_found(tmp_path):
    ck = tmp_path / "checkpoints"
    for it in (1, 2, 3):
        runs.write_checkpoint(_fake_save(FILES), ck, f"iter_{it:06d}", it, 100.0 * it)
    assert runs.latest_checkpoint(ck).iteration == 3
    # a kill during a write leaves a temp folder without marker: ignored
    _fake_save({"rllib_checkpoint.json": b"{}", "class_and_ctor_args.pkl": b"x"})(
        str(ck / ".tmp-iter_000004")
    )
    assert runs.latest_checkpoint(ck).iteration == 3
    # a truncated file (size differs from the marker) makes a checkpoint incomplete
    (ck / "iter_000003" / "learner_group" / "state.pkl").write_bytes(b"y" * 5)
    assert runs.latest_checkpoint(ck).iteration == 2
    # a folder with only the first files (the kill of the issue) is not complete
    bare = ck / "iter_000009"
    bare.mkdir()
    (bare / "rllib_checkpoint.json").write_text("{}")
    assert runs.is_complete(bare) is None and runs.latest_checkpoint(ck).iteration == 2


def test_final_is_replaced_atomically_and_pruning_keeps_the_last_k(tmp_path):
    ck = tmp_path / "checkpoints"
    for it in range(1, 7):
        runs.write_checkpoint(_fake_save(FILES), ck, f"iter_{it:06d}", it, it)
        runs.prune_checkpoints(ck, keep=2)
    assert sorted(p.name for p in ck.iterdir()) == ["iter_000005", "iter_000006"]
    runs.write_checkpoint(_fake_save(FILES), ck, "final", 6, 6)
    runs.write_checkpoint(_fake_save(FILES), ck, "final", 7, 7)
    assert runs.is_complete(ck / "final").iteration == 7
    # killed between the two renames: the old final waits aside, complete, and is found
    (ck / "final").rename(ck / ".old-final")
    assert runs.latest_checkpoint(ck).path.name == ".old-final"


def test_resolve_resume_accepts_a_run_dir_or_a_checkpoint_in_it(tmp_path):
    run = tmp_path / "run"
    (run / "checkpoints").mkdir(parents=True)
    runs.write_run(run, {"env_id": "e", "algo": "ppo", "preset": "tiny", "seed": 0})
    assert runs.resolve_resume(run) == (run, None)  # no checkpoint yet: restart at 0
    runs.write_checkpoint(_fake_save(FILES), run / "checkpoints", "iter_000002", 2, 2)
    assert runs.resolve_resume(run)[1].iteration == 2
    broken = run / "checkpoints" / "final"
    broken.mkdir()
    assert runs.resolve_resume(broken)[1].iteration == 2  # incomplete: the newest complete one
    with pytest.raises(ValueError, match="not a crowdgrid run"):
        runs.resolve_resume(tmp_path)
    with pytest.raises(ValueError, match="does not exist"):
        runs.resolve_resume(tmp_path / "nope")
    assert runs.load_run(run)["calls"] == []


def test_metrics_are_cut_back_to_the_checkpoint_and_deduplicated(tmp_path):
    path = tmp_path / "metrics.csv"
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        for it in (1, 2, 3, 3, 4, 5):
            w.writerow({"iteration": it, "timesteps": 10 * it, "return_mean": 0.5})
        fh.write("6,60")  # torn last line of a kill
    assert runs.truncate_metrics(path, 4, COLUMNS) == 4
    with path.open() as fh:
        assert [int(float(r["iteration"])) for r in csv.DictReader(fh)] == [1, 2, 3, 4]
    assert runs.truncate_metrics(tmp_path / "new.csv", 0, COLUMNS) == 0
    assert (tmp_path / "new.csv").read_text().strip() == ",".join(COLUMNS)


def test_run_json_is_written_atomically(tmp_path):
    runs.write_run(tmp_path, {"a": 1})
    assert json.loads((tmp_path / "run.json").read_text()) == {"a": 1}
    assert not list(tmp_path.glob(".*tmp"))


def test_restore_newest_skips_a_checkpoint_that_does_not_load(tmp_path, capsys):
    ck = tmp_path / "checkpoints"
    for it in (1, 2, 3):
        runs.write_checkpoint(_fake_save(FILES), ck, f"iter_{it:06d}", it, 100.0 * it)
    tried = []

    def restore(path: str) -> None:
        tried.append(path.rsplit("/", 1)[-1])
        if path.endswith("iter_000003"):
            raise RuntimeError("damaged")

    info = runs.restore_newest(restore, ck)
    assert info.iteration == 2 and tried == ["iter_000003", "iter_000002"]
    assert "iter_000003 does not load" in capsys.readouterr().err
    tried.clear()  # an explicit first choice goes first, then the others newest first
    assert runs.restore_newest(restore, ck, runs.is_complete(ck / "iter_000001")).iteration == 1
    assert tried == ["iter_000001"]
    assert runs.restore_newest(restore, tmp_path / "none") is None  # no checkpoint: start afresh
    with pytest.raises(RuntimeError, match="no checkpoint of the run loads"):
        runs.restore_newest(lambda p: 1 / 0, ck)
