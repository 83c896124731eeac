"""Whole-file writes (crowdgrid.envs.atomic): the target is replaced on success and untouched on failure."""

from __future__ import annotations

import pytest

from crowdgrid.envs.atomic import atomic_path, write_text_atomic


class WriterError(RuntimeError):
    pass


def test_success_replaces_the_file_only_at_the_end(tmp_path):
    target = tmp_path / "curves.png"
    target.write_bytes(b"old")
    with atomic_path(target) as tmp:
        assert tmp.parent == tmp_path and tmp.name.startswith(".") and tmp.suffix == ".png"
        tmp.write_bytes(b"new, part 1 ")
        assert target.read_bytes() == b"old"  # readers still see the old file mid-write
        with tmp.open("ab") as fh:
            fh.write(b"part 2")
    assert target.read_bytes() == b"new, part 1 part 2"
    assert [p.name for p in tmp_path.iterdir()] == ["curves.png"]  # no temp file left


@pytest.mark.parametrize("existing", [True, False])
def test_a_failing_writer_leaves_no_file_and_no_temp_file(tmp_path, existing):
    target = tmp_path / "run.json"
    if existing:
        target.write_text("kept")
    with pytest.raises(WriterError), atomic_path(target) as tmp:
        tmp.write_text("torn")
        raise WriterError
    assert [p.name for p in tmp_path.iterdir()] == (["run.json"] if existing else [])
    if existing:
        assert target.read_text() == "kept"


def test_a_writer_that_writes_nothing_fails_without_touching_the_target(tmp_path):
    target = tmp_path / "episode.gif"
    target.write_bytes(b"gif")
    with pytest.raises(FileNotFoundError), atomic_path(target):
        pass
    assert target.read_bytes() == b"gif"


def test_write_text_atomic(tmp_path):
    target = tmp_path / "results.md"
    write_text_atomic(target, "a\n")
    write_text_atomic(str(target), "b\n")  # str paths too; the second write replaces the first
    assert target.read_text() == "b\n"
    assert [p.name for p in tmp_path.iterdir()] == ["results.md"]
