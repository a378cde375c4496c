"""A node that cannot finish its DDS teardown still ends, soon after it began to stop.

Real rclpy processes started through `patrol_msgs_py.ros.runtime.main_entry`, each with one
method made to block for ten minutes: `destroy_node` (the teardown after the node's work) or
the node's own `stop` (its work), either in `time.sleep` (other Python threads run) or in a C
call that holds the GIL (no Python thread runs; CI saw a node stuck so). Without the watchdog
every one would run until SIGKILL. Then the ExitTimer on its own, and `patrol launch`'s side:
the stacks it asks for before it SIGKILLs a node, and the cut-off of its own teardown.
"""

from __future__ import annotations

import os
import signal
import sys
import textwrap
import time

import pytest

from ros_support import wait_for

from patrol_msgs_py.ros.runtime import BACKSTOP_S, EXIT_CRASH, EXIT_OK, STOP_GRACE_S

# Prepended to the scripts below: wait for a mutex that is never released, as a stuck DDS call
# might. A PyDLL call keeps the GIL, and unlike sleep() a mutex wait is not cut short by signals.
HOLD_THE_GIL = textwrap.dedent("""
    import ctypes

    def hold_the_gil_forever():
        libc, mutex = ctypes.PyDLL(None), ctypes.create_string_buffer(64)
        libc.pthread_mutex_lock(mutex)
        libc.pthread_mutex_lock(mutex)
""")

NODE = HOLD_THE_GIL + textwrap.dedent("""
    import sys, time
    from rclpy.node import Node
    from patrol_msgs_py.ros.runtime import main_entry

    MODE, HOLD = sys.argv[1:3]

    def block():
        if HOLD == "gil":
            hold_the_gil_forever()
        else:
            time.sleep(600)

    class Stuck(Node):
        def __init__(self):
            super().__init__("stuck_node")
            self.get_logger().info("spinning")

        def stop(self, reason):
            print(f"stop: {reason}", flush=True)
            if MODE == "stop":
                block()

        def destroy_node(self):
            if MODE == "teardown":
                block()
            super().destroy_node()

    main_entry(Stuck, "stuck_node")
""")


def _stop_stuck_node(stack, tmp_path, mode, hold):
    """Start the node, Ctrl-C it twice. -> (exit status, seconds from the first SIGINT, output)."""
    script = tmp_path / "stuck_node.py"
    script.write_text(NODE)
    proc = stack.command(f"{mode}-{hold}", [sys.executable, script, mode, hold], new_session=False)
    wait_for(lambda: "spinning" in proc.output(), 30, "the node to spin", stack)
    start = time.monotonic()
    proc.signal(signal.SIGINT)
    time.sleep(0.3)
    proc.signal(signal.SIGINT)  # a launcher's Ctrl-C arrives twice
    rc = proc.wait(timeout=STOP_GRACE_S + 20)
    took = time.monotonic() - start
    text = proc.output()
    assert "stop: signal" in text  # the node's own stop ran first, as for a clean stop
    return rc, took, text


@pytest.mark.timeout(60)
@pytest.mark.parametrize("mode,status,where", [
    ("teardown", EXIT_OK, "stuck in the DDS teardown"),
    ("stop", EXIT_CRASH, "stuck before its stop ended")])
def test_a_stuck_node_ends_after_the_grace_period(stack, tmp_path, mode, status, where):
    rc, took, text = _stop_stuck_node(stack, tmp_path, mode, "sleep")
    assert rc == status, text
    assert STOP_GRACE_S - 0.5 < took < STOP_GRACE_S + BACKSTOP_S - 0.2, took  # the thread's exit
    assert f"[stuck_node] still running {STOP_GRACE_S:g} s after it began to stop ({where})" in text
    if mode == "stop":  # every thread's stack shows where it hung
        assert "most recent call first" in text and "in stop" in text, text


@pytest.mark.timeout(60)
@pytest.mark.parametrize("mode,status", [("teardown", EXIT_OK), ("stop", EXIT_CRASH)])
def test_a_node_stuck_holding_the_gil_ends_after_the_backstop(stack, tmp_path, mode, status):
    """The watchdog thread cannot run; the C-level timers end the process BACKSTOP_S later."""
    rc, took, text = _stop_stuck_node(stack, tmp_path, mode, "gil")
    assert rc == status, text
    assert STOP_GRACE_S + BACKSTOP_S - 0.3 < took < STOP_GRACE_S + BACKSTOP_S + 4, took
    assert "still running" not in text  # it was not the thread
    if mode == "stop":  # faulthandler's dump: the main thread is in stop, inside block
        timeout = f"Timeout (0:00:{STOP_GRACE_S + BACKSTOP_S:02.0f})!"
        assert timeout in text and "in block" in text and "in stop" in text, text


EXIT_TIMER = HOLD_THE_GIL + textwrap.dedent("""
    import sys, time
    from patrol_msgs_py.ros.exit_timer import ExitTimer

    cancelled = ExitTimer.start(0.2, 9)
    cancelled.cancel()
    if sys.argv[1] == "cancel":
        time.sleep(0.8)
        sys.exit(0)
    assert ExitTimer.start(0.5, 7) is not None
    hold_the_gil_forever()
""")


@pytest.mark.timeout(60)
@pytest.mark.parametrize("case,status", [("fire", 7), ("cancel", 0)])
def test_exit_timer_ends_a_process_that_holds_the_gil(tmp_path, case, status):
    import subprocess

    script = tmp_path / "exit_timer.py"
    script.write_text(EXIT_TIMER)
    start = time.monotonic()
    done = subprocess.run([sys.executable, script, case], capture_output=True, text=True, timeout=30)
    assert done.returncode == status, done.stderr  # 9: a cancelled timer fired
    assert time.monotonic() - start < 10


IGNORES_SIGINT = textwrap.dedent("""
    import faulthandler, signal, time
    faulthandler.register(signal.SIGUSR1, all_threads=True)  # as every patrol node does
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    print("ready", flush=True)

    def hang_here():
        time.sleep(600)

    hang_here()
""")


@pytest.mark.timeout(60)
def test_the_launcher_gets_a_stack_from_a_node_it_has_to_kill(tmp_path):
    """`patrol launch`'s stop: SIGINT, and at the deadline SIGUSR1 (the node prints its stacks
    into its output) before SIGKILL, so the report shows where a node that did not end hung."""
    from patrol_policy import ros_processes as rp

    script = tmp_path / "ignores_sigint.py"
    script.write_text(IGNORES_SIGINT)
    node = rp.start(rp.NodeProcess("stubborn", [sys.executable, str(script)], "policy"),
                    dict(os.environ))
    reader = rp.read_output(node)
    wait_for(lambda: "ready" in node.tail, 30, "the process to start")
    start = time.monotonic()
    rp.stop([node], deadline_s=1.0)
    assert node.returncode == -signal.SIGKILL
    assert 1.0 <= time.monotonic() - start < 5
    reader.join(timeout=5)
    assert any("in hang_here" in line for line in node.tail), list(node.tail)


LAUNCHER_CLOSE = HOLD_THE_GIL + textwrap.dedent("""
    from patrol_policy.launcher import _close_monitor

    class TeardownHangs:  # the launcher's monitor, stuck in its DDS teardown holding the GIL
        def close(self):
            hold_the_gil_forever()

    print("final metrics: the report")  # stdout is a pipe here: block-buffered
    _close_monitor(TeardownHangs(), 130)
""")


@pytest.mark.timeout(60)
def test_the_launcher_ends_with_its_status_and_report_if_its_own_teardown_hangs(tmp_path):
    import subprocess

    script = tmp_path / "launcher_close.py"
    script.write_text(LAUNCHER_CLOSE)
    start = time.monotonic()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    done = subprocess.run([sys.executable, script], capture_output=True, text=True, timeout=40,
                          env=env)
    assert done.returncode == 130, done.stderr
    assert "final metrics: the report" in done.stdout  # flushed before the timer's _exit
    assert STOP_GRACE_S - 0.5 < time.monotonic() - start < STOP_GRACE_S + 10
