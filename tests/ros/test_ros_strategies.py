"""The field's strategies (issue 22) through the real stack: `patrol launch` in lockstep starts a
policy_node with `policy:=NAME` per robot, over DDS; each of the eight strategies drives one robot
of one of two teams (and a third team of cr, hcr, gbs, hpcc and dtag, whose interference handling
reads the other robots' moves), and the run equals the offline one."""

from __future__ import annotations

import pytest

from ros_support import BIN, assert_same_run, offline, read_results

STEPS = 300

TEAMS = [
    # (map, per-robot policies): every field strategy once
    ("irregular", ["cr", "hcr", "hpcc", "msp"]),
    ("grid", ["gbs", "sebs", "dtag", "markov"]),
    # the strategies with interference handling, together: it reads the other robots' moves
    ("irregular", ["cr", "hcr", "gbs", "hpcc", "dtag"]),
]


@pytest.mark.timeout(200)
@pytest.mark.parametrize("map_name,policies", TEAMS, ids=["+".join(t[1]) for t in TEAMS])
def test_field_strategies_run_in_ros_as_offline(stack, tmp_path, map_name, policies):
    seed, robots = 5, len(policies)
    out = tmp_path / "out"
    argv = [BIN / "patrol", "launch", "--map", map_name, "--robots", robots, "--steps", STEPS,
            "--seed", seed, "--rate", "0", "--out", out, "--no-progress"]
    for spec in policies:
        argv += ["--policy", spec]
    proc = stack.command("launch", argv)
    rc = proc.wait(timeout=180)
    assert rc == 0, proc.output()
    ros = read_results(out / "run.json")
    ref = offline(map_name, robots, policies, seed, STEPS)
    assert ros["policy"] == "mixed" and ros["policies"] == policies
    assert_same_run(ros, ref)
    assert ros["decisions"] > 4 * robots  # every robot decided repeatedly, not a fallback run
