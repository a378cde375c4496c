"""Lockstep parity: `patrol launch --rate 0` (separate processes over DDS) gives the run that
`patrol eval --runs 1` gives offline, on a synchronous map (grid) and an asynchronous one
(irregular), for every bundled strategy, per-robot policies and a random decision order; the
attack figures too (the metrics node's `attack_durations` parameter, or the map's default)."""

from __future__ import annotations

from pathlib import Path

import pytest

from ros_support import BIN, assert_same_run, gat_mat_installed, offline, read_results, wait_for

STEPS = 400

CASES = [
    # (map, robots, policies (one spec, or one per robot), order, attack durations (None: default))
    ("grid", 3, ["greedy"], "id", None),
    ("grid", 3, ["cbls"], "id", None),
    ("grid", 3, ["random"], "id", None),
    ("irregular", 4, ["greedy"], "id", [20, 5]),
    ("irregular", 4, ["cbls"], "id", None),
    ("irregular", 4, ["random"], "id", None),
    ("irregular", 4, ["greedy", "cbls:lookahead_weight=0.5", "random", "greedy"], "random", None),
]


def _launch(stack, tmp_path, map_name, robots, policies, order, seed, steps, durations=None):
    out = tmp_path / "out"
    argv = [BIN / "patrol", "launch", "--map", map_name, "--robots", robots, "--steps", steps,
            "--seed", seed, "--order", order, "--rate", "0", "--out", out, "--no-progress"]
    if durations:
        argv += ["--attack-durations", ",".join(map(str, durations))]
    for spec in policies:
        argv += ["--policy", spec]
    proc = stack.command("launch", argv)
    rc = proc.wait(timeout=150)
    text = proc.output()
    assert rc == 0, text
    return read_results(out / "run.json"), text


@pytest.mark.timeout(180)
@pytest.mark.parametrize("map_name,robots,policies,order,durations", CASES,
                         ids=[f"{c[0]}-{'+'.join(p.split(':')[0] for p in c[2])}-{c[3]}" for c in CASES])
def test_launch_lockstep_equals_offline(stack, tmp_path, map_name, robots, policies, order,
                                        durations):
    seed = 3
    ros, text = _launch(stack, tmp_path, map_name, robots, policies, order, seed, STEPS, durations)
    ref = offline(map_name, robots, policies[0] if len(policies) == 1 else policies, seed, STEPS,
                  order, attack_durations=durations)
    assert_same_run(ros, ref)  # the attack figures included
    if durations:
        assert list(ros["attacks"]) == [str(d) for d in sorted(durations)]
    assert set(ros) == set(ref)  # a mixed team's `policies` too (`patrol eval --team`)
    assert ros["order"] == order and ros["map"] == map_name and ros["robots"] == robots
    assert (ros["policy"], ros["params"]) == (ref["policy"], ref["params"])
    if len(policies) > 1:
        assert ros["policy"] == "mixed"
        assert ros["policies"] == ref["policies"] == [p.split(":")[0] for p in policies]
        assert ros["params"]["1"]["lookahead_weight"] == 0.5
    # the launcher prints the metrics it got from the results file
    assert f"AGI {ref['agi']:.3f}" in text and f"worst idleness {ref['worst_idleness']}" in text
    assert "steps/s" in text and "p99" in text
    for d in ros["attacks"]:
        assert f"attack of {d} steps caught: random {ros['attacks'][d]['random']:.3f}" in text


def _gat_mat_spec(tmp_path, map_name, robots) -> str:
    """The bundled model if there is one for this map and team, else an untrained network saved
    as a model file (parity needs the same weights on both sides, not good ones)."""
    from patrol_policy import plugin

    if plugin.bundled_model_path(map_name, robots).is_file():
        return "gat_mat"
    import torch

    from patrol_policy.checkpoint import save_checkpoint
    from patrol_policy.network import GatMatNet, NetConfig

    torch.manual_seed(0)
    path = tmp_path / f"untrained_{map_name}.pt"
    save_checkpoint(path, GatMatNet(NetConfig()), {"map": map_name, "robots": robots})
    return f"gat_mat:model={path}"


@pytest.mark.timeout(240)
@pytest.mark.skipif(not gat_mat_installed(), reason="the gat_mat policy is not installed")
@pytest.mark.parametrize("map_name,robots", [("strip", 2), ("grid", 3), ("irregular", 4)])
def test_launch_lockstep_gat_mat_equals_offline(stack, tmp_path, map_name, robots):
    spec = _gat_mat_spec(tmp_path, map_name, robots)
    ros, _ = _launch(stack, tmp_path, map_name, robots, [spec], "id", 1, 200)
    assert_same_run(ros, offline(map_name, robots, spec, 1, 200))


@pytest.mark.timeout(300)
@pytest.mark.skipif(not gat_mat_installed(), reason="the gat_mat policy is not installed")
def test_launch_gat_mat_takes_the_universal_model_where_no_per_map_one_fits(stack, tmp_path):
    """`--policy gat_mat` on a map without a per-map model: the launcher says it takes the
    universal model and the policy nodes run it; `gat_mat:model=universal` (the policy nodes'
    `-p gat_mat.model:=universal`) on grid runs it in place of grid's own model."""
    cumberland = str(Path(__file__).resolve().parents[1] / "data/patrolling_sim_maps/cumberland.graph")
    ros, text = _launch(stack, tmp_path / "a", cumberland, 4, ["gat_mat"], "id", 2, 150)
    assert "no per-map model for map 'cumberland' with 4 robots; using the universal model" in text
    assert_same_run(ros, offline(cumberland, 4, "gat_mat:model=universal", 2, 150))
    ros, _ = _launch(stack, tmp_path / "b", "grid", 3, ["gat_mat:model=universal"], "id", 2, 150)
    assert ros["params"]["model"] == "universal"
    assert_same_run(ros, offline("grid", 3, "gat_mat:model=universal", 2, 150))
    assert ros["intervals"] != offline("grid", 3, "gat_mat", 2, 150)["intervals"]


@pytest.mark.timeout(180)
@pytest.mark.skipif(not gat_mat_installed(), reason="the gat_mat policy is not installed")
def test_policy_nodes_of_a_bundled_model_run_without_torch(stack, tmp_path):
    """Robots 0 and 1 take grid's bundled model, which gat_mat decodes from its inference file;
    robot 2 takes a copy of the same model's .pt, outside the bundle, which goes through torch.
    After the run (which equals the offline one) only robot 2's process has torch's libraries
    mapped (/proc/PID/maps)."""
    from patrol_policy.plugin import MODELS_DIR

    copy = tmp_path / "grid_copy.pt"
    copy.write_bytes((MODELS_DIR / "grid_n3.pt").read_bytes())
    out = tmp_path / "run.json"
    team = [stack.node("policy", robot_id=r, policy="gat_mat", __ns=f"/robot_{r}",
                       **({"gat_mat.model": str(copy)} if r == 2 else {})) for r in range(3)]
    stack.node("coordinator")
    stack.node("sim", map="grid", robots=3, steps=300, seed=4)
    stack.node("metrics", output=str(out))
    wait_for(out.exists, 120, "the results file", stack)
    specs = ["gat_mat", "gat_mat", f"gat_mat:model={copy}"]
    assert_same_run(read_results(out), offline("grid", 3, specs, 4, 300))
    torch_mapped = [any(lib in Path(f"/proc/{p.pid}/maps").read_text()
                        for lib in ("libtorch", "libc10")) for p in team]
    assert all(p.alive() for p in team), stack.logs()
    assert torch_mapped == [False, False, True], stack.logs()
