"""Packaging (issue 2 item 1, DESIGN.md §2): real ament_python packages, installed (not
editable) into the venv with their entry points, ament index markers and bundled maps."""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from importlib.metadata import distribution, entry_points
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ["patrol_msgs_py", "patrol_sim", "patrol_baselines", "patrol_policy", "patrol_env"]
VENV = Path(sys.prefix)


def test_policy_and_command_entry_points():
    policies = {ep.name: ep.value for ep in entry_points(group="patrol.policies")}
    assert {"random", "greedy", "cbls", "cyclic"} <= set(policies)
    assert policies["greedy"].startswith("patrol_baselines.")
    commands = {ep.name for ep in entry_points(group="patrol.commands")}
    assert {"maps", "map", "bound", "eval"} <= commands
    scripts = {ep.name: ep.value for ep in entry_points(group="console_scripts")}
    assert scripts.get("patrol") == "patrol_sim.cli:main"


def test_every_ros_executable_has_a_console_script_and_a_wrapper():
    """`ros2 run <pkg> <exe>` (names.EXECUTABLES) -> an installed console script of the same
    package, and an sh wrapper in src/<pkg>/ros_executables/ that execs it."""
    from patrol_msgs_py.names import EXECUTABLES

    assert {("patrol_sim", "fleet_node"), ("patrol_sim", "fake_robots")} <= set(EXECUTABLES)
    scripts = {ep.name: ep for ep in entry_points(group="console_scripts")}
    for (pkg, exe), script in EXECUTABLES.items():
        assert script in scripts and scripts[script].value.startswith(f"{pkg}."), script
        wrapper = ROOT / "src" / pkg / "ros_executables" / exe
        assert f'exec "$(dirname "$0")/../../bin/{script}" "$@"' in wrapper.read_text(), wrapper
    assert scripts["patrol_fleet_node"].value == "patrol_sim.fleet_node:main"
    assert scripts["patrol_fake_robots"].value == "patrol_sim.fake_robots_node:main"


@pytest.mark.parametrize("pkg", ["patrol_sim", "patrol_baselines", "patrol_msgs_py", "patrol_env"])
def test_installed_non_editable(pkg):
    mod = __import__(pkg)
    path = Path(mod.__file__).resolve()
    assert "site-packages" in path.parts, path
    assert ROOT / "src" not in path.parents
    # no editable finder / .pth pointing back into the checkout
    dist = distribution(pkg)
    direct = dist.read_text("direct_url.json") or ""
    assert '"editable": true' not in direct


def test_pettingzoo_and_gymnasium_are_the_env_packages_own_dependencies():
    """Only patrol_env needs them (issue 23); it needs neither torch nor ROS."""
    def requires(pkg):
        return {r.split(";")[0].split(">")[0].split("=")[0].split("<")[0].strip().lower()
                for r in distribution(pkg).requires or []}

    assert {"pettingzoo", "gymnasium", "patrol_sim"} <= requires("patrol_env")
    assert not requires("patrol_env") & {"torch", "rclpy"}
    for pkg in ("patrol_msgs_py", "patrol_sim", "patrol_baselines", "patrol_policy"):
        assert not requires(pkg) & {"pettingzoo", "gymnasium"}, pkg


def test_bundled_maps_are_package_data():
    import patrol_sim.maps as maps

    d = maps.bundled_maps_dir()
    assert "site-packages" in d.parts and (d / "grid.yaml").is_file()
    assert {"strip", "grid", "irregular"} <= set(maps.bundled_map_names())


def test_bundled_maps_found_from_any_working_directory(patrol, tmp_path):
    for args in (["maps"], ["bound", "--map", "strip", "--robots", "2", "--steps", "100"]):
        r = patrol(*args, cwd=tmp_path)
        assert r.returncode == 0, r.stderr
    assert "irregular" in patrol("maps", cwd=tmp_path).stdout


@pytest.mark.parametrize("pkg", PACKAGES)
def test_each_src_folder_is_an_ament_python_package(pkg):
    base = ROOT / "src" / pkg
    root = ET.parse(base / "package.xml").getroot()
    assert root.tag == "package" and root.get("format") == "3"
    assert root.findtext("name") == pkg
    assert root.find("export/build_type").text == "ament_python"
    for tag in ("version", "description", "maintainer", "license"):
        assert (root.findtext(tag) or "").strip(), tag
    marker = base / "resource" / pkg
    assert marker.is_file()
    setup_py = (base / "setup.py").read_text()
    assert "share/ament_index/resource_index/packages" in setup_py and "package.xml" in setup_py
    assert (base / pkg / "__init__.py").is_file()
    cfg = base / "setup.cfg"
    if cfg.exists():
        text = cfg.read_text()
        assert "install_scripts" not in text and "script_dir" not in text
    # ROS packages come from requirements-ros.txt, never from install_requires
    for ros in ("rclpy", "std_msgs", "geometry_msgs"):
        assert f'"{ros}"' not in setup_py


@pytest.mark.parametrize("pkg", PACKAGES)
def test_ament_index_and_package_xml_installed(pkg):
    assert (VENV / "share" / "ament_index" / "resource_index" / "packages" / pkg).is_file()
    installed = VENV / "share" / pkg / "package.xml"
    assert installed.is_file()
    assert ET.parse(installed).getroot().findtext("name") == pkg
