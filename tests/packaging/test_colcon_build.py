"""The five packages build with colcon as ament_python packages, in the layout `ros2 run` uses."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
PACKAGES = ["patrol_msgs_py", "patrol_sim", "patrol_baselines", "patrol_policy", "patrol_env"]
COLCON = Path(sys.executable).with_name("colcon")


@pytest.fixture(scope="module")
def workspace(tmp_path_factory) -> Path:
    if not COLCON.exists():
        pytest.fail(f"colcon is not installed next to {sys.executable} (requirements.txt has it)")
    ws = tmp_path_factory.mktemp("ws")
    # A workspace holds the checkout under src/, as a user's clone would be.
    checkout = ws / "src" / "patrol"
    checkout.mkdir(parents=True)
    ignore = shutil.ignore_patterns("build", "*.egg-info", "__pycache__")
    shutil.copytree(REPO / "src", checkout / "src", symlinks=True, ignore=ignore)
    shutil.copytree(REPO / "maps", checkout / "maps")
    result = subprocess.run(
        [str(COLCON), "build", "--base-paths", str(ws / "src"), "--build-base", str(ws / "build"),
         "--install-base", str(ws / "install")],
        cwd=ws, capture_output=True, text=True, timeout=300,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return ws / "install"


def test_colcon_finds_five_ament_python_packages():
    out = subprocess.run([str(COLCON), "list", "--base-paths", str(REPO / "src")],
                         capture_output=True, text=True, timeout=60, check=True).stdout
    found = {line.split()[0]: line.split()[-1] for line in out.splitlines() if line.strip()}
    assert sorted(found) == sorted(PACKAGES)
    assert set(found.values()) == {"(ros.ament_python)"}


def test_install_has_ament_index_markers_and_package_xml(workspace):
    for pkg in PACKAGES:
        share = workspace / pkg / "share"
        assert (share / "ament_index" / "resource_index" / "packages" / pkg).is_file()
        assert (share / pkg / "package.xml").is_file()
    maps = sorted(p.name for p in (workspace / "patrol_sim" / "share" / "patrol_sim" / "maps").iterdir())
    assert maps == ["grid.yaml", "irregular.yaml", "strip.yaml"]
    launch = sorted(p.name for p in (workspace / "patrol_sim" / "share" / "patrol_sim" / "launch").glob("*.py"))
    assert launch == ["fleet.launch.py", "patrol.launch.py"]


def test_ros2_run_wrappers_exec_installed_console_scripts(workspace):
    wrappers = sorted((REPO / "src").glob("*/ros_executables/*"))
    for src in wrappers:
        pkg = src.parent.parent.name
        installed = workspace / pkg / "lib" / pkg / src.name
        assert installed.is_file(), f"{installed} missing: ros2 run {pkg} {src.name} would fail"
        assert os.access(installed, os.X_OK), f"{installed} is not executable"
        text = installed.read_text()
        target = text.split("../../bin/", 1)[1].split('"', 1)[0].split()[0]
        assert (workspace / pkg / "bin" / target).is_file(), f"{src.name} execs missing bin/{target}"


def test_colcon_installed_cli_runs_from_any_directory(workspace, tmp_path):
    site = [str(p) for p in sorted(workspace.glob("*/lib/python3*/site-packages"))]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(site))
    out = subprocess.run([sys.executable, str(workspace / "patrol_sim" / "bin" / "patrol"), "maps"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    rows = {line.split()[0]: line.split()[1:] for line in out.stdout.splitlines()[1:]}
    assert rows["grid"][:3] == ["25", "37", "25"]
    assert rows["irregular"][:3] == ["34", "39", "20"]


def test_colcon_installed_env_runs_an_episode(workspace, tmp_path):
    """patrol_env from the colcon install space (pettingzoo and gymnasium from the venv)."""
    site = [str(p) for p in sorted(workspace.glob("*/lib/python3*/site-packages"))]
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(site))
    code = ("import patrol_env, numpy as np\n"
            "e = patrol_env.env(map='strip', robots=2, steps=200)\n"
            "e.reset(seed=0)\n"
            "for a in e.agent_iter():\n"
            "    o, r, term, trunc, info = e.last()\n"
            "    e.step(None if term or trunc else int(np.flatnonzero(o['action_mask'])[0]))\n"
            "print(patrol_env.__file__, info['metrics']['steps'])\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    path, steps = out.stdout.split()
    assert path.startswith(str(workspace / "patrol_env")) and steps == "200"
