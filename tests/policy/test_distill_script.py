"""experiments/universal/distill.py: the divergence it minimises is 0 where the student is its
teacher and falls when it learns another one; its episodes follow the teacher's law; bad tasks
are refused in one line. experiments/universal/amortized/calibrate_draws.py: the draws it
selects and the generated maps it refuses."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from patrol_policy.checkpoint import net_from_checkpoint, read_checkpoint
from patrol_policy.fast_forward import NumpyGatMat
from patrol_policy.features import map_context
from patrol_policy.network import GraphTensors
from patrol_policy.plugin import bundled_model_named

from policy_support import script_module

SCRIPT = Path(__file__).resolve().parents[2] / "experiments" / "universal" / "distill.py"


def _module():
    return script_module(SCRIPT, "distill", register=True)  # for its dataclass's annotations


def _student():
    """The universal network and its default temperature."""
    data = read_checkpoint(bundled_model_named("universal_rl"))
    return net_from_checkpoint(data), float(data["meta"]["temperature"])


def _decisions(dm, task, net, steps=300):
    data = dm.Decisions()
    dm.collect(task, data, NumpyGatMat.from_net(net), follow_teacher=True, seeds=[5], steps=steps)
    return data


def test_the_universal_model_as_its_own_teacher_has_divergence_zero():
    dm = _module()
    net, temperature = _student()
    task = dm.parse_task("irregular:4", False)  # four robots: buffers that claim neighbours
    assert task.anchor and task.teacher == {"model": dm.UNIVERSAL}
    data = _decisions(dm, task, net)
    inp, prior, teacher = data.tensors()
    graph = GraphTensors.from_context(map_context(task.patrol_map, task.robots))
    with torch.no_grad():
        kl = dm.divergence(net, inp, graph, prior, teacher, temperature).item()
    # the student's law is the plugin's (temperature, prior, exclusive rule) to float rounding
    assert abs(kl) < 1e-4
    assert len(data.rows) > 20


def test_learning_another_teacher_lowers_the_divergence():
    dm = _module()
    net, temperature = _student()
    task = dm.parse_task("strip:2:strip_n2_trained:0.7", True)
    assert not task.anchor and task.teacher["targets"] == "exclusive"
    inp, prior, teacher = _decisions(dm, task, net).tensors()
    graph = GraphTensors.from_context(map_context(task.patrol_map, task.robots))
    with torch.no_grad():
        before = dm.divergence(net, inp, graph, prior, teacher, temperature).item()
    assert before > 0.05  # two different models: their laws differ
    torch.manual_seed(0)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    for _ in range(30):
        opt.zero_grad()
        dm.divergence(net, inp, graph, prior, teacher, temperature).backward()
        opt.step()
    with torch.no_grad():
        after = dm.divergence(net, inp, graph, prior, teacher, temperature).item()
    assert after < 0.5 * before


def test_recorded_teacher_laws_are_distributions_over_free_neighbours():
    dm = _module()
    net, temperature = _student()
    task = dm.parse_task("grid:3:grid_n3:0.6", True)
    data = _decisions(dm, task, net, steps=200)
    ctx = map_context(task.patrol_map, task.robots)
    for x, own, buf_target, _, buf_len, prior, p_teacher in data.rows:
        assert p_teacher.sum() == pytest.approx(1.0)
        real = ctx.nbr_mask[own]
        assert np.all(p_teacher[~real] == 0) and np.all(prior[~real] == 0)
        claimed = np.isin(ctx.nbr_idx[own], buf_target[:buf_len]) & real
        if (real & ~claimed).any():  # the exclusive rule: no mass where another robot heads
            assert np.all(p_teacher[claimed] == 0)


@pytest.mark.parametrize("task, message", [
    ("grid:x:grid_n3:0.6", "task 'grid:x:grid_n3:0.6': expected a positive integer"),
    ("grid:3:grid_n3", "task 'grid:3:grid_n3': expected MAP:N:MODEL:T"),
    ("grid:3:grid_n3:0", "task 'grid:3:grid_n3:0':"),
    ("grid:3:nomodel:0.5", "no bundled model named 'nomodel'"),
])
def test_bad_tasks_are_refused_in_one_line(task, message, tmp_path):
    out = tmp_path / "m.pt"
    proc = subprocess.run([sys.executable, str(SCRIPT), "--task", task, "--out", str(out)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in proc.stderr
    assert not out.exists()


def test_a_kept_map_with_a_weight_is_in_every_step_and_every_round(tmp_path):
    dm = _module()
    held = dm.parse_task("strip:2", False, 3.0)
    assert not held.anchor and held.weight == 3.0 and held.teacher == {"model": dm.UNIVERSAL}
    assert held.kept and not dm.parse_task("grid:3:universal:0.5", True).kept
    assert dm.parse_task("strip:2", False).anchor  # without a weight: one of the anchors
    out = tmp_path / "m.pt"
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "--task", "grid:3:grid_n3:0.6", "--keep", "strip:2",
         "--keep-weight", "3", "--anchors", "0", "--rounds", "2", "--episodes", "1",
         "--steps", "150", "--updates", "2", "--batch", "16", "--out", str(out)],
        capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    log = read_checkpoint(out)["meta"]["distilled"]["log"]
    first, last = log[0], log[-1]
    # its episodes are collected in both rounds, as a taught task's are
    assert 0 < first["decisions"]["strip/2 (kept)"] < last["decisions"]["strip/2 (kept)"]
    # before any step the student is the bundled model, its own teacher there
    assert first["kept_kl"] < 1e-4 and first["task_kl"] > 0.01
    assert first["anchor_kl"] == 0


def test_a_start_with_a_dense_team_temperature_is_its_own_teacher_there(tmp_path):
    """--start universal: the bundled model runs at T = 4 on teams whose R is below 23.875
    steps, so on such a team the student's loss must use that temperature, not the file's 0.5:
    before any step the kept map's divergence is 0 (it would not be at T = 0.5)."""
    import yaml

    from patrol_sim.generator import generate_map
    from patrol_sim.maps import map_from_dict
    from patrol_sim.tour import ideal_revisit_interval

    doc = generate_map("ring", 16, 2718)
    assert ideal_revisit_interval(map_from_dict(doc), 8) < 23.875
    dense = tmp_path / "ring16.yaml"
    dense.write_text(yaml.safe_dump(doc))
    out = tmp_path / "m.pt"
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "--start", "universal", "--task", "grid:3:grid_n3:0.6",
         "--keep", f"{dense}:8", "--keep-weight", "1", "--anchors", "0", "--rounds", "1",
         "--episodes", "1", "--steps", "150", "--updates", "1", "--batch", "64",
         "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    data = read_checkpoint(out)
    first = data["meta"]["distilled"]["log"][0]
    assert first["kept_kl"] < 1e-4 and first["task_kl"] > 0.01
    assert data["meta"]["temperature_below"] == [[23.875, 4.0]]  # the start's metadata goes on


def test_a_teacher_at_its_own_defaults_decides_at_the_temperature_and_prior_its_file_keeps(
        tmp_path):
    from patrol_policy.checkpoint import save_checkpoint

    dm = _module()
    net, _ = _student()
    data = read_checkpoint(bundled_model_named("universal"))
    meta = dict(data["meta"], temperature=4.0, idleness_weight=64.0)  # as calibrate writes it
    path = tmp_path / "calibrated.pt"
    save_checkpoint(str(path), net_from_checkpoint(data), meta)
    task = dm.parse_task(f"grid:3:{path}:own", True)
    assert task.teacher == {"model": str(path), "targets": "exclusive"} and not task.anchor
    spelled_out = dm.Task("grid/3", task.patrol_map, 3, {
        "model": "universal", "temperature": 4.0, "idleness_weight": 64.0,
        "targets": "exclusive"}, False)
    default = dm.Task("grid/3", task.patrol_map, 3, {"model": "universal"}, False)
    laws = [_decisions(dm, t, net, steps=200).rows for t in (task, spelled_out, default)]
    own, explicit, bundled = ([np.asarray(row[-1]) for row in rows] for rows in laws)
    assert len(own) == len(explicit) > 10
    assert all(np.allclose(a, b, atol=1e-6) for a, b in zip(own, explicit))
    # and that is not the bundled model's own law (T = 0.5, κ = 16)
    assert not all(a.shape == b.shape and np.allclose(a, b, atol=1e-3) for a, b in zip(own, bundled))


CALIBRATE_DRAWS = SCRIPT.parent / "amortized" / "calibrate_draws.py"


def _calibrate_draws_module():
    _module()  # calibrate_draws imports distill from beside its folder
    return script_module(CALIBRATE_DRAWS, "calibrate_draws")


def test_selected_draws_are_the_first_with_the_team_size_and_dead_ends_asked_for():
    cd = _calibrate_draws_module()
    dist = cd.training_distribution()
    chosen = cd.selected_draws(dist, 640000, 3, 2, 0.3)
    assert [c[0] for c in chosen] == sorted(c[0] for c in chosen)
    picked = {c[0] for c in chosen}
    matches = 0
    for index in range(640000, chosen[-1][0] + 1):  # every draw up to the last one picked
        d = dist.draw(index)
        match = d.robots == 2 and cd.dead_end_share(d.map) >= 0.3
        assert match == (index in picked)
        matches += match
    assert matches == 3
    for index, family, nodes, seed, robots in chosen:
        assert dist.draw(index).map.name == f"{family}-{nodes}-s{seed}" and robots == 2
    # no selection: consecutive draws, as amort1's and amort2's teachers were drawn
    assert [c[0] for c in cd.selected_draws(dist, 620000, 4, None, 0.0)] == list(range(620000, 620004))


@pytest.mark.parametrize("text, message", [
    ("wing:12:4", "FAMILY one of office"),  # not a training family
    ("office:12", "expected FAMILY:NODES:N"),
    ("office:x:4", "--generated 'office:x:4'"),
    ("office:12:13", "than robots (13)"),  # more robots than patrol nodes
])
def test_bad_generated_maps_are_refused_in_one_line(text, message):
    cd = _calibrate_draws_module()
    with pytest.raises(Exception) as err:
        cd.generated_case(text, 5151)
    assert message in str(err.value) and "\n" not in str(err.value)
