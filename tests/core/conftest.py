"""Fixtures of the core tests: map files on disk and the installed `patrol` command."""

from __future__ import annotations

import pytest
import yaml

from core_support import PATROL, run_patrol


@pytest.fixture
def write_map(tmp_path):
    """write_map(doc_or_text, name='m.yaml') -> Path of a map file in tmp_path."""

    def write(doc, name="m.yaml"):
        path = tmp_path / name
        path.write_text(doc if isinstance(doc, str) else yaml.safe_dump(doc))
        return path

    return write


@pytest.fixture
def patrol():
    assert PATROL.is_file(), f"{PATROL} missing: run ./dev setup"
    return run_patrol
