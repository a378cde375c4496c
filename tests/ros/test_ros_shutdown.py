"""A node that cannot finish its DDS teardown still ends, soon after it began to stop.

Real rclpy processes started through `patrol_msgs_py.ros.runtime.main_entry`, each with one
method made to block for ten minutes: `destroy_node` (the teardown after the node's work) or
the node's own `stop` (its work). Without the watchdog both would run until SIGKILL.
"""

from __future__ import annotations

import signal
import sys
import textwrap
import time

import pytest

from ros_support import wait_for

from patrol_msgs_py.ros.runtime import EXIT_CRASH, EXIT_OK, STOP_GRACE_S

NODE = textwrap.dedent("""
    import sys, time
    from rclpy.node import Node
    from patrol_msgs_py.ros.runtime import main_entry

    MODE = sys.argv[1]

    class Stuck(Node):
        def __init__(self):
            super().__init__("stuck_node")
            self.get_logger().info("spinning")

        def stop(self, reason):
            print(f"stop: {reason}", flush=True)
            if MODE == "stop":
                time.sleep(600)

        def destroy_node(self):
            if MODE == "teardown":
                time.sleep(600)
            super().destroy_node()

    main_entry(Stuck, "stuck_node")
""")


@pytest.mark.timeout(60)
@pytest.mark.parametrize("mode,status,where", [
    ("teardown", EXIT_OK, "stuck in the DDS teardown"),
    ("stop", EXIT_CRASH, "stuck before its stop ended")])
def test_a_stuck_node_ends_after_the_grace_period(stack, tmp_path, mode, status, where):
    script = tmp_path / "stuck_node.py"
    script.write_text(NODE)
    proc = stack.command(mode, [sys.executable, script, mode], new_session=False)
    wait_for(lambda: "spinning" in proc.output(), 30, "the node to spin", stack)
    start = time.monotonic()
    proc.signal(signal.SIGINT)
    time.sleep(0.3)
    proc.signal(signal.SIGINT)  # a launcher's Ctrl-C arrives twice
    rc = proc.wait(timeout=STOP_GRACE_S + 20)
    took = time.monotonic() - start
    text = proc.output()
    assert rc == status, text
    assert STOP_GRACE_S - 0.5 < took < STOP_GRACE_S + 5, took
    assert "stop: signal" in text  # the node's own stop ran first, as for a clean stop
    assert f"[stuck_node] still running {STOP_GRACE_S:g} s after it began to stop ({where})" in text
    if mode == "stop":  # every thread's stack shows where it hung
        assert "most recent call first" in text and "in stop" in text, text
