"""Result files are written completely or not at all (issue 2, Bad input)."""

from __future__ import annotations

import json
import os
import stat

import pytest

from patrol_sim.files import OutputError, StagedFiles, prepare_output_dir, write_json_atomic


def test_staged_files_appear_only_on_commit(tmp_path):
    with StagedFiles(tmp_path) as staged:
        staged.write_text("a.txt", "alpha")
        staged.write_text("b.txt", "beta")
        assert not (tmp_path / "a.txt").exists() and not (tmp_path / "b.txt").exists()
    assert (tmp_path / "a.txt").read_text() == "alpha" and (tmp_path / "b.txt").read_text() == "beta"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt"]


def test_staged_files_discarded_on_error(tmp_path):
    (tmp_path / "a.txt").write_text("old")
    with pytest.raises(RuntimeError):
        with StagedFiles(tmp_path) as staged:
            staged.write_text("a.txt", "new")
            staged.write_text("b.txt", "half")
            raise RuntimeError("crash in the middle")
    assert (tmp_path / "a.txt").read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]  # no temporaries left


def test_committed_files_follow_the_umask(tmp_path):
    old = os.umask(0o027)
    try:
        write_json_atomic(tmp_path / "r.json", {"x": 1})
    finally:
        os.umask(old)
    assert json.loads((tmp_path / "r.json").read_text()) == {"x": 1}
    assert stat.S_IMODE((tmp_path / "r.json").stat().st_mode) == 0o640


def test_prepare_output_dir(tmp_path):
    assert prepare_output_dir(tmp_path / "a" / "b").is_dir()
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutputError, match="cannot write to output directory"):
        prepare_output_dir(tmp_path / "f" / "sub")
    with pytest.raises(OutputError):
        prepare_output_dir(tmp_path / "f")
    assert list((tmp_path / "a" / "b").iterdir()) == []  # the probe is gone
