"""Fixtures of the ROS tests: real node processes talking over real DDS on loopback.

Every test gets its own ROS_DOMAIN_ID (so tests cannot hear each other, nor other runs on this
machine), discovery limited to this host, a temporary ROS_LOG_DIR, and a `stack` that stops
every process it started (SIGINT, then SIGKILL after a deadline) when the test ends.
"""

from __future__ import annotations

import itertools
import os
import re
import shutil
import sys
import tempfile
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from ros_support import BIN, SCRIPTS, Stack, worker_domains  # noqa: E402

# Domains 1..100 (Fast DDS maps each to its own ports); start from this process's id so that two
# test sessions running at once are unlikely to share one. PATROL_TEST_DOMAINS=LO-HI gives a test
# session a range of its own (for several checkouts tested at once on one machine).
_DOMAIN_RANGE = tuple(int(x) for x in os.environ.get("PATROL_TEST_DOMAINS", "1-100").split("-"))
# Under pytest-xdist (`./dev test` runs the suite on every core) each worker takes its own slice
# of the range, so that no two workers' tests can ever share a domain.
if os.environ.get("PYTEST_XDIST_WORKER", "").startswith("gw"):
    _DOMAIN_RANGE = worker_domains(_DOMAIN_RANGE, int(os.environ["PYTEST_XDIST_WORKER"][2:]),
                                   int(os.environ["PYTEST_XDIST_WORKER_COUNT"]))
_SRC = Path(__file__).resolve().parents[2] / "src"
_DOMAINS = itertools.count((os.getpid() * 7) % (_DOMAIN_RANGE[1] - _DOMAIN_RANGE[0] + 1))


def pytest_configure(config):
    # xdist declares its mark itself; without it (`-p no:xdist`) the mark would be unknown
    config.addinivalue_line("markers", "xdist_group(name): tests that run on one xdist worker")


def pytest_collection_modifyitems(config, items):
    """The ROS tests run one at a time (on one xdist worker) beside the other tests: each starts
    several node processes whose start-up deadlines assume a core they need not share with
    another stack."""
    here = Path(__file__).parent
    for item in items:
        if here in Path(item.path).parents:
            item.add_marker(pytest.mark.xdist_group("ros"))


@pytest.hookimpl(hookwrapper=True, tryfirst=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    setattr(item, f"rep_{call.when}", outcome.get_result())


@pytest.fixture(scope="session")
def ros_tmp_root():
    """Our own temporary root: pytest's shared basetemp rotation (keep 3 sessions) could remove
    a directory that a running node still writes to when other pytest sessions start."""
    root = Path(tempfile.mkdtemp(prefix="patrol-ros-tests-"))
    yield root
    if not any(root.iterdir()):
        root.rmdir()


@pytest.fixture
def tmp_path(ros_tmp_root, request):
    """Per test; removed when the test passed, kept (with every node's log) when it failed."""
    d = ros_tmp_root / re.sub(r"[^\w.-]+", "_", request.node.name)[:100]
    d.mkdir()
    yield d
    rep = getattr(request.node, "rep_call", None)
    if rep is not None and rep.passed:
        shutil.rmtree(d, ignore_errors=True)


@pytest.fixture(scope="session", autouse=True)
def ros_session_env(ros_tmp_root):
    for script in SCRIPTS.values():
        if not (BIN / script).is_file():
            pytest.fail(f"{BIN / script} missing: run ./dev setup")
    saved = {k: os.environ.get(k) for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOG_DIR")}
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    log_dir = Path(tempfile.mkdtemp(prefix="patrol-ros-log-"))
    os.environ["ROS_LOG_DIR"] = str(log_dir)
    yield
    shutil.rmtree(log_dir, ignore_errors=True)
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


@pytest.fixture
def domain_id() -> int:
    low, high = _DOMAIN_RANGE
    return low + next(_DOMAINS) % (high - low + 1)


@pytest.fixture
def ros_env(domain_id) -> dict:
    env = dict(os.environ)
    # the nodes run the installed console scripts; of PYTHONPATH only this checkout's own package
    # folders (src/<package>) go through, so that a checkout whose venv holds another checkout's
    # installed copy (a git worktree) can run its ROS tests against its own code
    own = [p for p in env.pop("PYTHONPATH", "").split(os.pathsep)
           if p and Path(p).resolve().parent == _SRC]
    if own:
        env["PYTHONPATH"] = os.pathsep.join(own)
    env.update(ROS_DOMAIN_ID=str(domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               RCUTILS_COLORIZED_OUTPUT="0", PYTHONUNBUFFERED="1")
    return env


@pytest.fixture
def stack(ros_env, tmp_path):
    s = Stack(ros_env, tmp_path)
    try:
        yield s
    finally:
        s.stop_all()


@pytest.fixture
def peer(domain_id):
    """An rclpy node in this test process, on the test's domain: `peer.node`, `peer.spin(s)`."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from patrol_msgs_py.ros.runtime import make_executor

    class Peer:
        def __init__(self):
            self.context = rclpy.Context()
            rclpy.init(context=self.context, domain_id=domain_id,
                       signal_handler_options=SignalHandlerOptions.NO)
            self.node = rclpy.create_node("test_peer", context=self.context)
            self.executor = make_executor(context=self.context)
            self.executor.add_node(self.node)

        def spin(self, seconds: float):
            import time

            end = time.monotonic() + seconds
            while time.monotonic() < end:
                self.executor.spin_once(timeout_sec=min(0.05, max(0.0, end - time.monotonic())))

        def spin_until(self, predicate, timeout: float, what: str, stack=None):
            import time

            end = time.monotonic() + timeout
            while time.monotonic() < end:
                if predicate():
                    return
                self.executor.spin_once(timeout_sec=0.05)
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}"
                                 + (f"\n{stack.logs()}" if stack is not None else ""))

        def close(self):
            self.node.destroy_node()
            rclpy.try_shutdown(context=self.context)

    p = Peer()
    try:
        yield p
    finally:
        p.close()
