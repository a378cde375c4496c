"""Helpers of the gat_mat tests: small untrained networks and random mid-run decisions.

A module of its own (not conftest.py) so that test files can import it by a name no other test
folder uses: `pytest tests/policy tests/ros` then collects both folders.
"""

import contextlib
import io
import os
import subprocess

import numpy as np
import torch

from patrol_sim.engine import Engine
from patrol_sim.policy import make_policy

from patrol_policy.features import VisitMemory
from patrol_policy.network import GatMatNet, NetConfig


def make_net(feature_set="extended", seed=0, **kw):
    torch.manual_seed(seed)
    net = GatMatNet(NetConfig(feature_set=feature_set, **kw))
    net.eval()
    return net


def model_file(tmp_path, name, **meta):
    """An untrained model file for grid with 3 robots (extended features, seed 4), with `meta`
    added to its metadata; its path as a string."""
    from patrol_policy.checkpoint import save_checkpoint

    path = tmp_path / name
    save_checkpoint(path, make_net(seed=4), {"map": "grid", "robots": 3, **meta})
    return str(path)


def random_decisions(m, robots, count, seed):
    """Mid-run states of random walks, one deciding robot each, with the buffer that robot
    would see and a `VisitMemory` that saw every round (for the `history` feature set)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        eng = Engine(m, robots, seed=int(rng.integers(1 << 30)), steps=0)
        memory = VisitMemory(m.num_patrol)
        for _ in range(int(rng.integers(0, 40))):
            memory.update(eng.observation().last_visit)
            for r in eng.deciding():
                nb = m.neighbours[eng.robot_node[r]]
                eng.assign(r, nb[int(rng.integers(len(nb)))])
            eng.advance()
        obs = eng.observation()
        memory.update(obs.last_visit)
        robot, buffer = deciding_robot(eng, m, rng)
        out.append((obs.idleness, obs.robot_node, obs.robot_target, obs.robot_remaining,
                    robot, buffer, memory))
    return out


def deciding_robot(eng, m, rng):
    """A random robot of the round deciding now, and the action buffer it sees: the travelling
    robots' targets, then random moves of the robots that decide before it."""
    buffer = eng.travelling_buffer()
    order = eng.order.arrange(eng.deciding())
    j = int(rng.integers(len(order)))
    for r in order[:j]:
        nb = m.neighbours[eng.robot_node[r]]
        buffer.append((r, nb[int(rng.integers(len(nb)))]))
    return order[j], buffer


def plugin_probs(grid, path, seed=7, **params):
    """A gat_mat plugin for the first deciding robot of a mid-run grid state (five rounds of
    every robot taking its first neighbour) and its action distribution there."""
    eng = Engine(grid, 3, seed=seed, steps=0)
    for _ in range(5):
        for r in eng.deciding():
            eng.assign(r, grid.neighbours[eng.robot_node[r]][0])
        eng.advance()
    r = eng.order.arrange(eng.deciding())[0]
    pol = make_policy("gat_mat", grid, r, 3, 0, {"model": path, **params})
    return pol, pol.probabilities(eng.observation(), eng.travelling_buffer())


def patrol_here(*args, cwd=None) -> subprocess.CompletedProcess:
    """`patrol ARGS` run in this process as its console script runs it (`patrol_sim.cli.main`),
    returning what `subprocess.run(capture_output=True, text=True)` would. A command that
    trains pays torch's start-up (its imports and the optimiser's first step, about 5 s) once
    per test process rather than once per command. torch's thread count, which `patrol train
    --threads` sets, is put back afterwards. test_training.py runs the console script itself."""
    from patrol_sim.cli import main

    argv = [str(a) for a in args]
    out, err = io.StringIO(), io.StringIO()
    threads = torch.get_num_threads()
    try:
        with (contextlib.chdir(cwd or os.getcwd()), contextlib.redirect_stdout(out),
              contextlib.redirect_stderr(err)):
            try:
                rc = main(argv)
            except SystemExit as exc:  # argparse's errors and --help
                rc = exc.code if isinstance(exc.code, int) else int(exc.code is not None)
    finally:
        torch.set_num_threads(threads)
    return subprocess.CompletedProcess(["patrol", *argv], rc, out.getvalue(), err.getvalue())


def script_module(path, name: str, register: bool = False):
    """A script of experiments/ or benchmarks/ loaded as a module `name`, without running its
    main; `register` puts it in sys.modules first (a dataclass of the script resolves its
    annotations through it)."""
    import importlib.util
    import sys

    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    if register:
        sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def assert_refused(proc: subprocess.CompletedProcess) -> None:
    """A command's refusal of bad input, as the project's CLIs refuse it: exit status 2 and one
    line on stderr, no traceback."""
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr


def sigint_as_at_a_terminal() -> None:
    """A `preexec_fn` for a child that a test stops with SIGINT: its SIGINT back to the default,
    so that Python makes it KeyboardInterrupt, as at a terminal. A child of a non-interactive
    shell's background job would otherwise inherit it ignored, and the signal would not reach it."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)
