"""Fixtures of the core tests: map files on disk and the installed `patrol` command."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

VENV_BIN = Path(sys.executable).parent
PATROL = VENV_BIN / "patrol"


@pytest.fixture
def write_map(tmp_path):
    """write_map(doc_or_text, name='m.yaml') -> Path of a map file in tmp_path."""

    def write(doc, name="m.yaml"):
        path = tmp_path / name
        path.write_text(doc if isinstance(doc, str) else yaml.safe_dump(doc))
        return path

    return write


def run_patrol(*args, cwd=None, timeout=120):
    """Run the installed `patrol` console script (a real subprocess)."""
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    return subprocess.run([str(PATROL), *map(str, args)], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)


@pytest.fixture
def patrol():
    assert PATROL.is_file(), f"{PATROL} missing: run ./dev setup"
    return run_patrol
