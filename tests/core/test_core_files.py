"""Result files are written completely or not at all (issue 2, Bad input)."""

from __future__ import annotations

import json
import os
import stat

import pytest

from patrol_sim.files import (OutputError, StagedFiles, prepare_output_dir, prepare_output_file,
                              write_atomically, write_json_atomic)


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


def test_a_commit_that_meets_a_directory_renames_nothing(tmp_path):
    (tmp_path / "b.txt").mkdir()  # made while the files were written
    with pytest.raises(OutputError) as err:
        with StagedFiles(tmp_path) as staged:
            staged.write_text("a.txt", "alpha")
            staged.write_text("b.txt", "beta")
    assert str(err.value) == f"cannot write {tmp_path / 'b.txt'}: it is a directory"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.txt"]  # no a.txt, no temporaries


def test_prepare_output_dir_refuses_a_directory_where_a_result_file_goes(tmp_path):
    (tmp_path / "out" / "agi.png").mkdir(parents=True)
    prepare_output_dir(tmp_path / "out", ["summary.json"])  # other names: fine
    with pytest.raises(OutputError, match=r"cannot write .*agi\.png: it is a directory"):
        prepare_output_dir(tmp_path / "out", ["summary.json", "agi.png"])


def test_prepare_output_file_names_the_file_and_makes_its_directory(tmp_path):
    assert prepare_output_file(tmp_path / "new" / "m.pt") == tmp_path / "new" / "m.pt"
    assert (tmp_path / "new").is_dir() and not list((tmp_path / "new").iterdir())
    (tmp_path / "d.pt").mkdir()
    with pytest.raises(OutputError, match=r"cannot write .*d\.pt: it is a directory"):
        prepare_output_file(tmp_path / "d.pt")
    (tmp_path / "plain").write_text("x")
    with pytest.raises(OutputError) as err:
        prepare_output_file(tmp_path / "plain" / "m.pt")
    assert str(err.value).startswith(f"cannot write {tmp_path / 'plain' / 'm.pt'}: its directory")


def test_write_atomically_refuses_a_directory_without_leaving_a_temporary(tmp_path):
    (tmp_path / "m.npz").mkdir()
    with pytest.raises(OutputError, match="it is a directory"):
        write_atomically(tmp_path / "m.npz", lambda tmp: open(tmp, "w").write("x"))
    assert [p.name for p in tmp_path.iterdir()] == ["m.npz"]
