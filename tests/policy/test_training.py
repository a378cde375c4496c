"""A short real training and the `patrol train / reproduce / frontier` commands."""

import csv
import json
import statistics
import subprocess
import sys
import textwrap
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

PATROL = str(Path(sys.executable).parent / "patrol")  # the console script

from patrol_sim.evaluation import resolve_policies, run_one
from patrol_sim.maps import load_map

from patrol_policy.frontier_comparison import compare_frontiers
from patrol_policy.checkpoint import CheckpointError, load_model, read_checkpoint, save_checkpoint
from patrol_policy.plugin import bundled_model_named, bundled_model_path
from patrol_policy.ppo import PPOConfig, Trainer, budget_spent, last_batch_seconds


def _mean_agi(path, m, robots, seeds, steps):
    spec = resolve_policies([f"gat_mat:model={path}"])[0]
    return statistics.fmean(run_one(m, robots, spec, s, steps).metrics.agi for s in seeds)


def test_short_training_beats_the_untrained_policy(tmp_path):
    cfg = PPOConfig(map="strip", robots=2, seed=1, episodes=96, num_envs=8, steps=300,
                    update_epochs=4, threads=1)
    trainer = Trainer(cfg)
    untrained = tmp_path / "untrained.pt"
    trainer.save(untrained)
    model = tmp_path / "trained.pt"
    last = trainer.train(model, progress=False)
    m = load_map("strip")
    seeds = range(500, 506)
    before = _mean_agi(untrained, m, 2, seeds, 1000)
    after = _mean_agi(model, m, 2, seeds, 1000)
    assert after < 0.7 * before, (before, after)
    # the log has one row per update with every named number, and the learning curve exists
    rows = list(csv.DictReader(open(model.with_suffix(".csv"))))
    assert len(rows) == 12 and int(rows[-1]["episodes"]) == 96
    assert float(rows[-1]["agi"]) == pytest.approx(last["agi"])
    assert model.with_suffix(".png").stat().st_size > 1000
    _, meta = load_model(model)
    assert meta["map"] == "strip" and meta["robots"] == 2 and meta["episodes"] == 96


def test_rollouts_record_what_the_torch_network_gives_for_the_current_weights():
    """The trainer acts through the numpy mirror of its network: the log-probabilities and values
    it records are the torch network's for the same inputs, also after an update and after an
    edit of the weights (the mirror is rebuilt whenever they change)."""
    import torch

    from patrol_policy.network import InputTensors

    cfg = PPOConfig(map="grid", robots=3, seed=4, episodes=4, num_envs=2, steps=120, threads=1,
                    feature_set="history", gat_blocks=2, critic_time=True)
    tr = Trainer(cfg)

    def check(ro):
        with torch.no_grad():
            logits, value = tr.net(InputTensors.from_numpy(ro.inputs), tr.graph)
        logp = torch.log_softmax(logits, -1).gather(1, torch.from_numpy(ro.action)[:, None])
        assert np.isfinite(ro.logp).all()
        np.testing.assert_allclose(ro.logp, logp.squeeze(-1).numpy(), atol=1e-4)
        np.testing.assert_allclose(ro.value, value.numpy(), atol=1e-4)

    parts = tr.collect()
    check(parts[0].rollout)  # one map: one part
    tr.update(parts)
    check(tr.collect()[0].rollout)
    with torch.no_grad():
        tr.net.value_head[2].bias.add_(3.0)  # the critic only: the actor's numbers stay
        tr.net.q_final.weight.mul_(-1.0)  # the actor: every logit changes
    check(tr.collect()[0].rollout)


def test_resume_continues_where_it_stopped(tmp_path):
    out = tmp_path / "m.pt"
    # constant lr: the annealing schedule depends on the planned episodes, which resuming extends
    cfg = PPOConfig(map="grid", robots=3, seed=2, episodes=4, num_envs=2, steps=60, threads=1,
                    anneal_lr=False)
    Trainer(cfg).train(out, progress=False)
    cfg2 = PPOConfig(map="grid", robots=3, seed=2, episodes=8, num_envs=2, steps=60, threads=1,
                     anneal_lr=False)
    tr = Trainer(cfg2, resume=str(out))
    assert tr.episodes_done == 4 and tr.update_index == 2
    tr.train(out, progress=False)
    rows = list(csv.DictReader(open(out.with_suffix(".csv"))))
    assert [int(r["update"]) for r in rows] == [1, 2, 3, 4]
    # same seed, same run: the resumed training equals one that never stopped
    straight = tmp_path / "s.pt"
    Trainer(cfg2).train(straight, progress=False)
    a, _ = load_model(out)
    b, _ = load_model(straight)
    for (ka, va), (kb, vb) in zip(a.state_dict().items(), b.state_dict().items()):
        assert ka == kb and (va - vb).abs().max().item() < 1e-5, ka


def test_resume_into_a_new_file_writes_the_whole_log(tmp_path):
    """The log beside a resumed model holds every update, also when `--out` is a new file and
    when no episodes are left (as when only a temperature is stored)."""
    cfg = PPOConfig(map="grid", robots=3, seed=2, episodes=4, num_envs=2, steps=60, threads=1)
    first = tmp_path / "first.pt"
    Trainer(cfg).train(first, progress=False)
    same = tmp_path / "same.pt"
    Trainer(cfg, resume=str(first)).train(same, progress=False)
    assert [int(r["update"]) for r in csv.DictReader(open(same.with_suffix(".csv")))] == [1, 2]
    more = tmp_path / "more.pt"
    Trainer(replace(cfg, episodes=6), resume=str(first)).train(more, progress=False)
    rows = list(csv.DictReader(open(more.with_suffix(".csv"))))
    assert [int(r["update"]) for r in rows] == [1, 2, 3]
    assert rows[:2] == list(csv.DictReader(open(first.with_suffix(".csv"))))


def test_stop_after_is_the_start_of_the_planned_training(tmp_path):
    """`stop_after` stops with the learning-rate schedule of the planned `episodes`: what a
    wall-time stop did can be rerun exactly, and resuming it finishes the planned training."""
    cfg = dict(map="grid", robots=3, seed=4, episodes=8, num_envs=2, steps=60, threads=1)
    full = tmp_path / "full.pt"
    Trainer(PPOConfig(**cfg)).train(full, progress=False)
    part = tmp_path / "part.pt"
    Trainer(PPOConfig(**cfg, stop_after=4)).train(part, progress=False)
    rows_full = list(csv.DictReader(open(full.with_suffix(".csv"))))
    rows_part = list(csv.DictReader(open(part.with_suffix(".csv"))))
    assert len(rows_part) == 2 and len(rows_full) == 4
    for a, b in zip(rows_part, rows_full):
        assert a["lr"] == b["lr"] and a["agi"] == b["agi"] and a["policy_loss"] == b["policy_loss"]
    assert float(rows_part[1]["lr"]) < float(rows_part[0]["lr"])  # annealed over 8, not 4
    tr = Trainer(PPOConfig(**cfg), resume=str(part))
    tr.train(part, progress=False)
    a, _ = load_model(part)
    b, _ = load_model(full)
    for (ka, va), (kb, vb) in zip(a.state_dict().items(), b.state_dict().items()):
        assert (va - vb).abs().max().item() < 1e-5, ka


def test_max_minutes_counts_the_time_of_every_sitting(tmp_path):
    """The wall-time budget is the training's, over resumes: a budget the earlier sittings
    spent stops a resume before any update; a larger one lets it go on to the planned end."""
    cfg = dict(map="grid", robots=3, seed=6, episodes=6, num_envs=2, steps=60, threads=1)
    out = tmp_path / "budget.pt"
    first = Trainer(PPOConfig(**cfg, max_minutes=1e-9))  # spent by the first update
    first.train(out, progress=False)
    assert first.update_index == 1 and first.episodes_done == 2
    spent = Trainer(PPOConfig(**cfg, max_minutes=first.wall_s / 60.0), resume=str(out))
    spent.train(out, progress=False)
    assert spent.update_index == 1 and spent.episodes_done == 2
    assert len(list(csv.DictReader(open(out.with_suffix(".csv"))))) == 1
    more = Trainer(PPOConfig(**cfg, max_minutes=60.0), resume=str(out))
    more.train(out, progress=False)
    assert more.episodes_done == 6 and more.wall_s > first.wall_s


def test_the_budget_expects_the_next_batch_to_take_as_long_as_the_last():
    # three updates per batch; rows carry the training time after each update
    rows = [{"wall_s": w} for w in (10.0, 20.0, 30.0, 42.0, 50.0, 66.0)]
    assert last_batch_seconds([], 3) == 0.0
    assert last_batch_seconds(rows[:2], 3) == 0.0  # no whole batch yet
    assert last_batch_seconds(rows[:3], 3) == 30.0  # the first batch, from 0
    assert last_batch_seconds(rows, 3) == 36.0  # 66 - 30
    assert last_batch_seconds(rows, 1) == 16.0
    # 66 s spent, the next batch expected to take 36 s: 102 s in all
    assert not budget_spent(66.0, 36.0, 0.0)  # no budget
    assert budget_spent(66.0, 36.0, 101.0 / 60)
    assert not budget_spent(66.0, 36.0, 102.0 / 60)
    assert budget_spent(66.0, 0.0, 66.0 / 60)  # spent, and nothing to expect
    assert not budget_spent(66.0, 0.0, 67.0 / 60)


def test_max_minutes_stops_before_a_batch_that_would_end_past_it(tmp_path):
    """With a budget of 1.5 batches' time, the batch after the first is expected to end past
    it and does not start (a rule that waits until the budget is spent would start it); with
    2.5 batches' time it does."""
    cfg = dict(map="grid", robots=3, seed=6, episodes=8, num_envs=2, steps=60, threads=1)
    out = tmp_path / "budget.pt"
    first = Trainer(PPOConfig(**cfg, stop_after=2))
    first.train(out, progress=False)
    batch_min = first.wall_s / 60.0
    short = Trainer(PPOConfig(**cfg, max_minutes=1.5 * batch_min), resume=str(out))
    short.train(out, progress=False)
    assert short.update_index == 1 and short.episodes_done == 2
    longer = Trainer(PPOConfig(**cfg, max_minutes=2.5 * batch_min), resume=str(out))
    longer.train(out, progress=False)
    assert longer.episodes_done >= 4


def test_part_episode_rollouts_update_within_episodes_and_resume_between_them(tmp_path):
    """rollout_steps: three updates per batch of 240-step episodes, AGI logged where episodes
    end, the lr annealed over all updates; a stop falls between episodes, so resuming it
    equals the unbroken training."""
    cfg = dict(map="grid", robots=3, seed=5, episodes=4, num_envs=2, steps=240,
               rollout_steps=80, threads=1)
    full = tmp_path / "full.pt"
    Trainer(PPOConfig(**cfg)).train(full, progress=False)
    rows = list(csv.DictReader(open(full.with_suffix(".csv"))))
    assert [int(r["episodes"]) for r in rows] == [0, 0, 2, 2, 2, 4]
    ended = [r["agi"] != "nan" for r in rows]
    assert ended == [False, False, True, False, False, True]
    assert float(rows[-1]["lr"]) == pytest.approx(5e-4 * (1 - 5 / 6))
    part = tmp_path / "part.pt"
    tr = Trainer(PPOConfig(**cfg, stop_after=1))
    tr.train(part, progress=False)
    assert tr.update_index == 3 and tr.episodes_done == 2  # not inside the first episodes
    Trainer(PPOConfig(**cfg), resume=str(part)).train(part, progress=False)
    a, _ = load_model(part)
    b, _ = load_model(full)
    for (ka, va), (kb, vb) in zip(a.state_dict().items(), b.state_dict().items()):
        assert (va - vb).abs().max().item() < 1e-5, ka


def test_an_interrupted_training_leaves_a_log_and_curve_that_match_its_checkpoint(tmp_path):
    """Ctrl-C (a KeyboardInterrupt between updates) after the checkpoint of update 4 and two
    more updates: the log and the curve are those of the checkpoint's 4 updates, not 6. A
    resume goes on from them with no update logged twice (the log used to be appended to as the
    training went, so the same stop left 6 rows, and the resume logged updates 5 and 6 again)."""
    out = tmp_path / "m.pt"
    cfg = PPOConfig(map="grid", robots=3, seed=2, episodes=20, num_envs=2, steps=40, threads=1)

    def stop_at_update_6(row):
        if row["update"] == 6:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        Trainer(cfg).train(out, progress=False, save_every=2, log=stop_at_update_6)
    logged = [int(r["update"]) for r in csv.DictReader(open(out.with_suffix(".csv")))]
    assert read_checkpoint(out)["train"]["update"] == 4 and logged == [1, 2, 3, 4]
    assert out.with_suffix(".png").is_file()
    assert not [p.name for p in tmp_path.iterdir() if p.name.endswith(".tmp")]
    Trainer(replace(cfg, episodes=14), resume=str(out)).train(out, progress=False)
    assert [int(r["update"]) for r in csv.DictReader(open(out.with_suffix(".csv")))] == list(range(1, 8))


def test_a_diverging_training_exits_2_with_one_line_and_writes_nothing(tmp_path):
    """A learning rate far too high makes the weights NaN at the first update: one line naming
    it, exit 2, no model, log or curve (it used to be torch.multinomial's traceback, exit 1,
    and a log of NaN losses)."""
    out = tmp_path / "diverged.pt"
    proc = _patrol("train", "--map", "grid", "--robots", "3", "--episodes", "8", "--envs", "4",
                   "--steps", "60", "--lr", "1e10", "--out", str(out), "--no-progress")
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr, proc.stderr
    assert "training diverged at update 1" in proc.stderr and "--lr" in proc.stderr
    assert not any(out.with_suffix(s).exists() for s in (".pt", ".csv", ".png"))


def _patrol(*args):
    return subprocess.run([PATROL, *args], capture_output=True,
                          text=True)


def test_train_command_writes_model_log_and_curve(tmp_path):
    out = tmp_path / "cli.pt"
    proc = _patrol("train", "--map", "grid", "--robots", "3", "--episodes", "2", "--envs", "2",
                   "--steps", "40", "--seed", "3", "--gamma", "0.995", "--d-model", "16",
                   "--global-blocks", "1", "--out", str(out),
                   "--no-progress")
    assert proc.returncode == 0, proc.stderr
    assert out.is_file() and out.with_suffix(".csv").is_file() and out.with_suffix(".png").is_file()
    _, meta = load_model(out)
    assert meta["command"].startswith("patrol train") or "train" in meta["command"]
    config = read_checkpoint(out)["train"]["config"]
    assert config["gamma"] == 0.995 and config["d_model"] == 16
    net, _ = load_model(out)
    assert net.cfg.d_model == 16 and net.embed.out_features == 16
    assert config["global_blocks"] == 1 and len(net.global_blocks) == 1


@pytest.mark.parametrize("args", [
    ["train", "--map", "nowhere", "--robots", "3", "--out", "x.pt"],
    ["train", "--map", "grid", "--robots", "0", "--out", "x.pt"],
    ["train", "--map", "grid", "--robots", "3", "--out", "x.txt"],
    ["train", "--map", "grid", "--robots", "30", "--out", "x.pt"],
    ["train", "--map", "grid", "--robots", "3", "--out", "x.pt", "--resume", "missing.pt"],
    ["train", "--map", "grid", "--robots", "3", "--out", "x.pt", "--stop-after", "-1"],
    ["train", "--map", "grid", "--robots", "3", "--out", "x.pt", "--hg-weight", "-0.5"],
    ["train", "--map", "grid", "--robots", "3", "--out", "x.pt", "--features", "idleness"],
    ["train", "--map", "grid", "--robots", "3", "--out", "x.pt", "--hg-weight", "0.3",
     "--hg-weight-max", "0.2"],
    ["train", "--map", "grid", "--robots", "3", "--out", "x.pt", "--hg-weight", "0.2",
     "--hg-weight-max", "0.4", "--default-hg-weight", "0.5"],
    ["train", "--map", "grid", "--robots", "3", "--out", "x.pt", "--default-hg-weight", "0.5"],
    ["train", "--map", "grid", "--robots", "3", "--out", "x.pt", "--rollout-steps", "20"],
    ["train", "--map", "grid", "--robots", "3", "--out", "x.pt", "--hg-credit", "final"],
    ["train", "--map", "grid", "--robots", "3", "--out", "x.pt", "--gamma", "0"],
    ["train", "--map", "grid", "--robots", "3", "--out", "x.pt", "--d-model", "30"],
    ["train", "--map", "grid", "--robots", "3", "--out", "x.pt", "--global-blocks", "-1"],
    ["frontier", "--map", "grid", "--robots", "3", "--temperature", "1,-2", "--out", "o"],
    ["frontier", "--map", "grid", "--robots", "3", "--model", "missing.pt", "--out", "o"],
    ["frontier", "--map", "grid", "--robots", "3", "--softmax-temperature", "0.1,0", "--out", "o"],
    # an empty item or a repeated temperature, which would be dropped without a word
    *(["frontier", "--map", "grid", "--robots", "3", flag, value, "--runs", "1", "--steps", "10",
       "--out", "o"] for flag in ("--temperature", "--softmax-temperature")
      for value in ("1,,2", "1,1", "0.5,0.50")),
    ["frontier", "--map", "grid", "--robots", "3", "--seed", "-1", "--runs", "1", "--steps", "10",
     "--out", "o"],
    # a baseline list with an empty item, whose item was dropped without a word
    ["frontier", "--map", "grid", "--robots", "3", "--baselines", "greedy,,cbls", "--runs", "1",
     "--steps", "10", "--out", "o"],
    ["reproduce", "--runs", "0", "--out", "o"],
    ["reproduce", "--seed", "-1", "--runs", "1", "--steps", "10", "--out", "o"],
])
def test_bad_input_exits_2_with_one_line(tmp_path, args):
    proc = subprocess.run([PATROL, *args], capture_output=True,
                          text=True, cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr, proc.stderr
    assert not (tmp_path / "o").exists() and not (tmp_path / "x.pt").exists()


def _mains_in_one_process(cwd, command_lines):
    """`patrol`'s main on each command line in turn, in one fresh process: [(exit status,
    whether torch was imported by then)], and that process's stderr."""
    script = textwrap.dedent("""
        import json, sys
        from patrol_sim.cli import main
        seen = []
        for args in json.loads(sys.argv[1]):
            try:
                code = main(args)
            except SystemExit as stop:  # argparse's own errors and --help
                code = stop.code
            seen.append([code, "torch" in sys.modules])
        print(json.dumps(seen))
    """)
    proc = subprocess.run([sys.executable, "-c", script, json.dumps(command_lines)],
                          capture_output=True, text=True, cwd=cwd, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return [tuple(x) for x in json.loads(proc.stdout.splitlines()[-1])], proc.stderr


def test_bad_train_flags_are_refused_before_torch_is_imported(tmp_path):
    """Flags, maps and teams are checked before the trainer (and torch) is imported."""
    base = ["train", "--map", "grid", "--robots", "3", "--out", "x.pt"]
    bad = [["train", "--map", "nowhere", "--robots", "3", "--out", "x.pt"],
           ["train", "--map", "grid", "--robots", "30", "--out", "x.pt"],
           [*base, "--gamma", "0"], [*base, "--d-model", "30"], [*base, "--features", "idle"],
           [*base, "--default-hg-weight", "0.5"], [*base[:-1], "x.txt"], ["train", "--help"]]
    seen, _ = _mains_in_one_process(tmp_path, bad)
    assert [code for code, _ in seen] == [2] * (len(bad) - 1) + [0]
    assert not any(torch for _, torch in seen)
    assert list(tmp_path.iterdir()) == []


def test_an_out_that_cannot_be_written_is_refused_before_the_training(tmp_path):
    """The model, its .csv log and its .png curve: a directory in the place of one, or a folder
    that cannot be made, is one line naming the path, before torch is imported."""
    (tmp_path / "d.pt").mkdir()
    (tmp_path / "m.csv").mkdir()
    (tmp_path / "plain").write_text("x")
    base = ["train", "--map", "grid", "--robots", "3", "--episodes", "16", "--out"]
    seen, stderr = _mains_in_one_process(
        tmp_path, [[*base, "d.pt"], [*base, "m.pt"], [*base, "plain/m.pt"]])
    assert seen == [(2, False)] * 3
    lines = stderr.strip().splitlines()
    assert lines == ["patrol train: error: cannot write d.pt: it is a directory",
                     "patrol train: error: cannot write m.csv: it is a directory",
                     "patrol train: error: cannot write plain/m.pt: its directory plain: "
                     "Not a directory"], stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.pt", "m.csv", "plain"]


def test_frontier_and_reproduce_write_their_results(tmp_path):
    out = tmp_path / "frontier"
    proc = _patrol("frontier", "--map", "grid", "--robots", "3", "--temperature", "0.5,2",
                   "--softmax-temperature", "0.05,0.5",
                   "--runs", "2", "--steps", "200", "--baselines", "greedy", "--out", str(out),
                   "--attack-durations", "30,10",
                   "--no-progress")
    assert proc.returncode == 0, proc.stderr
    text = (out / "frontier.md").read_text()
    assert "gat_mat T=0.5" in text and "gat_mat T=2" in text and "greedy" in text
    assert (out / "frontier.png").stat().st_size > 1000
    assert (out / "frontier_attack.png").stat().st_size > 1000
    front = json.loads((out / "summary.json").read_text())
    assert front["inputs"]["attack_durations"] == [10, 30]
    assert "timing d=10" in text and "timing d=30" in text and "random d=10" in text
    # softmax's sweep: its rows, and the comparison recomputed from the rows' means
    assert "softmax t=0.05" in text and "softmax t=0.5" in text
    assert front["inputs"]["softmax_temperatures"] == [0.05, 0.5]
    pol = front["policies"]
    gat = [(pol[k]["agi"]["mean"], pol[k]["entropy"]["mean"])
           for k in ("gat_mat:temperature=0.5", "gat_mat:temperature=2")]
    soft = [(t, pol[f"softmax:temperature={t:g}"]["agi"]["mean"],
             pol[f"softmax:temperature={t:g}"]["entropy"]["mean"]) for t in (0.05, 0.5)]
    expected = compare_frontiers(gat, soft)
    assert front["softmax_comparison"] == json.loads(json.dumps(expected.record()))
    verdict = "holds" if expected.holds else "fails"
    assert f"verdict: {verdict}" in text and f"verdict: {verdict}" in proc.stdout
    assert "| softmax temperature | AGI | H_G | inside gat_mat's AGI range |" in text
    rep = tmp_path / "rep"
    proc = _patrol("reproduce", "--runs", "2", "--steps", "150", "--out", str(rep), "--no-progress")
    assert proc.returncode == 0, proc.stderr
    md = (rep / "results.md").read_text()
    for name in ("strip", "grid", "irregular"):
        assert f"## {name}" in md
        assert (rep / f"{name}_agi.png").is_file() and (rep / f"{name}_entropy.png").is_file()
    for policy in ("gat_mat", "cbls", "cbls:prior=current", "greedy", "random", "softmax", "cyclic", "cr",
                   "hcr", "hpcc", "msp",
                   "gbs", "sebs", "dtag", "markov"):
        assert f"| {policy} |" in md
    # each map's section names the model and temperature gat_mat ran with: the calibrated one
    summary = json.loads((rep / "summary.json").read_text())
    for name, robots in (("strip", 2), ("grid", 3), ("irregular", 4)):
        path = bundled_model_path(name, robots)
        meta = read_checkpoint(path)["meta"]
        temperature, targets = meta["temperature"], meta.get("targets", "shared")
        assert summary[name]["gat_mat"] == {"model": str(path), "temperature": temperature,
                                            "targets": targets}
        section = md.split(f"## {name}")[1].split("##")[0]
        assert f"gat_mat: model `{path.name}`, temperature {temperature:g}, targets {targets}" in section
        # softmax at its documented default temperature, named likewise
        assert summary[name]["softmax"] == {"temperature": 0.05}
        assert "softmax: temperature 0.05" in section and "| softmax |" in section
        # the attack figures at the map's default durations, as columns of its table
        durations = summary[name]["inputs"]["attack_durations"]
        assert len(durations) == 2
        header = next(line for line in section.splitlines() if line.startswith("| policy"))
        for d in durations:
            for col in (f"random d={d}", f"random worst d={d}", f"timing d={d}"):
                assert f"| {col} |" in header + " |"
        assert "timing" in summary[name]["policies"]["greedy"]["attacks"][str(durations[0])]


def test_critic_time_trains_resumes_and_must_match_on_resume(tmp_path):
    """A `critic_time` training stores the flag with the model, resumes from it, and refuses to
    resume a checkpoint trained without it; the time it feeds the critic is t / steps of each
    decision (0 at the first round)."""
    out = tmp_path / "ct.pt"
    cfg = PPOConfig(map="grid", robots=3, seed=2, episodes=2, num_envs=2, steps=60, threads=1,
                    critic_time=True)
    tr = Trainer(cfg)
    ro = tr.env.run([0, 1], tr.act)
    assert ro.inputs.time.min() == 0.0 and 0.0 < ro.inputs.time.max() < 1.0
    steps = ro.inputs.time * 60  # decision times are whole steps
    assert np.allclose(steps, np.rint(steps), atol=1e-4)
    tr.train(out, progress=False)
    net, _ = load_model(out)
    assert net.cfg.critic_time
    more = PPOConfig(map="grid", robots=3, seed=2, episodes=4, num_envs=2, steps=60, threads=1,
                     critic_time=True)
    assert Trainer(more, resume=str(out)).episodes_done == 2
    plain = PPOConfig(map="grid", robots=3, seed=2, episodes=4, num_envs=2, steps=60, threads=1)
    with pytest.raises(CheckpointError, match="--critic-time off differs from the checkpoint's on"):
        Trainer(plain, resume=str(out))
    wider = PPOConfig(map="grid", robots=3, seed=2, episodes=4, num_envs=2, steps=60, threads=1,
                      critic_time=True, global_blocks=1)
    with pytest.raises(CheckpointError, match="--global-blocks 1 differs from the checkpoint's 0"):
        Trainer(wider, resume=str(out))


# -- what a resume keeps, checks and refuses --------------------------------------------------
def _start_interruptible(cwd, *args):
    """`patrol train` in a process of its own whose SIGINT is Python's KeyboardInterrupt, as at
    a terminal."""
    from policy_support import sigint_as_at_a_terminal

    return subprocess.Popen([PATROL, "train", *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=sigint_as_at_a_terminal)


def test_an_interrupted_and_resumed_training_keeps_its_first_command_and_stored_defaults(tmp_path):
    """Ctrl-C after the first periodic checkpoint: that checkpoint already carries the command
    and the --default-* settings and the --init record, and the resume with the same flags
    (its --episodes a few past the checkpoint's) chains its command after the first. (The
    periodic saves used to carry no metadata: the resumed model held only the resume command,
    and its temperature and init_training were gone.)"""
    import signal
    import time

    flags = ["--map", "strip", "--robots", "2", "--envs", "2", "--steps", "50",
             "--default-temperature", "0.3", "--out", "fi.pt", "--no-progress"]
    first = ["--init", "universal", "--episodes", "400", *flags]
    proc = _start_interruptible(tmp_path, *first)
    out = tmp_path / "fi.pt"
    deadline = time.monotonic() + 240
    while not out.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    data = read_checkpoint(out)
    done = data["train"]["episodes"]
    assert 0 < done < 400
    meta = data["meta"]
    first_command = "patrol train " + " ".join(first)
    assert meta["command"] == first_command and meta["temperature"] == 0.3
    universal = read_checkpoint(bundled_model_named("universal"))
    assert meta["init_training"]["command"] == universal["meta"]["command"]
    resume = ["--resume", "fi.pt", "--episodes", str(done + 2), *flags]
    proc = subprocess.run([PATROL, "train", *resume], cwd=tmp_path, capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stderr
    meta = read_checkpoint(out)["meta"]
    assert meta["command"] == f"{first_command} ; patrol train {' '.join(resume)}"
    assert meta["temperature"] == 0.3 and meta["episodes"] == done + 2
    assert meta["init_training"]["command"] == universal["meta"]["command"]


def test_a_training_stops_before_its_next_update_after_a_dropped_ctrl_c(tmp_path, monkeypatch):
    """A Ctrl-C that Python dropped (patrol_sim.cli.raise_if_interrupted) ends the training before
    its next update, leaving the last checkpoint as it was (here: none)."""
    from patrol_sim import cli

    monkeypatch.setattr(cli, "_interrupted", True)
    trainer = Trainer(PPOConfig(map="strip", robots=2, seed=0, episodes=4, num_envs=2, steps=50,
                                threads=1))
    with pytest.raises(KeyboardInterrupt):
        trainer.train(tmp_path / "x.pt", progress=False)
    assert trainer.update_index == 0 and not (tmp_path / "x.pt").exists()


TINY = ["--map", "strip", "--robots", "2", "--episodes", "2", "--envs", "2", "--steps", "50",
        "--no-progress"]


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    """A finished tiny training on a copy of strip.yaml (c.pt, c.csv, c.png in its folder)."""
    where = tmp_path_factory.mktemp("tiny")
    (where / "s.yaml").write_bytes((Path(load_map("strip").source)).read_bytes())
    proc = subprocess.run([PATROL, "train", *TINY[:1], "s.yaml", *TINY[2:], "--out", "c.pt"],
                          cwd=where, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return where


def _copied_checkpoint(tiny, tmp_path):
    for suffix in (".pt", ".csv", ".png"):
        (tmp_path / f"c{suffix}").write_bytes((tiny / f"c{suffix}").read_bytes())
    (tmp_path / "s.yaml").write_bytes((tiny / "s.yaml").read_bytes())
    return {p.name: p.read_bytes() for p in tmp_path.iterdir()}


def test_a_resume_with_changed_hyperparameters_is_refused_naming_the_flag(tiny_checkpoint,
                                                                         tmp_path):
    """Every flag that shaped the checkpoint's updates must be given as in the first sitting:
    one line naming the flag, its value and the checkpoint's, exit 2, no file touched (they
    used to be taken silently and recorded although earlier updates used the old ones)."""
    before = _copied_checkpoint(tiny_checkpoint, tmp_path)
    base = ["train", "--map", "s.yaml", *TINY[2:], "--resume", "c.pt", "--out", "c.pt"]
    changed = [("--lr", "0.01", "0.0005"), ("--seed", "7", "0"), ("--steps", "60", "50"),
               ("--envs", "4", "2"), ("--gamma", "0.9", "0.99"), ("--epochs", "2", "4"),
               ("--hg-weight", "0.5", "0.0"), ("--target-entropy", "0.3", "0.0"),
               ("--rollout-steps", "40", "0"), ("--gae-lambda", "0.5", "0.95")]
    lines = [[*base, flag, value] for flag, value, _ in changed]
    seen, stderr = _mains_in_one_process(tmp_path, lines)
    assert [code for code, _ in seen] == [2] * len(changed), stderr
    said = stderr.strip().splitlines()
    assert len(said) == len(changed), stderr
    for line, (flag, value, old) in zip(said, changed):
        given = str(type(eval(old))(value))  # as the config holds it: 0.01, 7, 0.5
        assert (f"{flag} {given} differs from the checkpoint's {old}; resume with the flags of "
                f"the first sitting") in line, line
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_a_resume_may_change_the_budget_and_finds_its_map_by_content(tiny_checkpoint, tmp_path):
    """--episodes, --max-minutes, --stop-after and --threads may change between sittings; the
    map is the checkpoint's when its graph is, whatever the path says, and a map file
    overwritten with another graph is refused."""
    _copied_checkpoint(tiny_checkpoint, tmp_path)
    rest = [*TINY[2:], "--resume", "c.pt", "--out", "c.pt"]
    more = ["--episodes", "4", "--max-minutes", "30", "--stop-after", "4", "--threads", "2"]
    seen, stderr = _mains_in_one_process(tmp_path, [
        ["train", "--map", str(tmp_path / "s.yaml"), *rest, *more],  # the same file, absolute
        ["train", "--map", "strip", *rest, "--episodes", "4"],  # the bundled strip: its graph
    ])
    assert seen[0][0] == 0 and seen[1][0] == 0, stderr
    config = read_checkpoint(tmp_path / "c.pt")["train"]["config"]
    assert config["episodes"] == 4 and config["threads"] == 1 and config["map"] == "strip"
    text = Path(load_map("strip").source).read_text()
    (tmp_path / "s.yaml").write_text(text.replace("[0, 1, 5]", "[0, 1, 6]", 1))
    assert load_map(tmp_path / "s.yaml").action_edges != load_map("strip").action_edges
    kept = (tmp_path / "c.pt").read_bytes()
    seen, stderr = _mains_in_one_process(tmp_path, [["train", "--map", "s.yaml", *rest]])
    assert seen[0][0] == 2 and "--map s.yaml is not the map" in stderr, stderr
    assert (tmp_path / "c.pt").read_bytes() == kept


def test_a_refused_training_leaves_the_existing_files_and_makes_no_folders(tiny_checkpoint,
                                                                         tmp_path):
    """Refusals that only the trainer finds (rollout steps too short for the map) come before
    any output is prepared: the earlier training's log stays, and no folder is made for a new
    --out (the log used to be deleted and the folders made first)."""
    before = _copied_checkpoint(tiny_checkpoint, tmp_path)
    base = ["train", "--map", "s.yaml", *TINY[2:], "--rollout-steps", "3"]
    seen, stderr = _mains_in_one_process(tmp_path, [[*base, "--out", "c.pt"],
                                                    [*base, "--out", "new/sub/x.pt"]])
    assert [code for code, _ in seen] == [2, 2], stderr
    assert stderr.count("rollout_steps must be 0 or at least") == 2, stderr
    assert not (tmp_path / "new").exists()
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_a_shape_flag_given_with_init_must_be_the_models(tmp_path):
    """With --init the network is the model's: a shape flag given explicitly, even at its
    default value, is refused unless it is the model's (universal: history features, 3 GAT
    blocks; `--features extended` and `--gat-blocks 1` used to train the model's network
    silently)."""
    base = ["train", *TINY, "--init", "universal"]
    seen, stderr = _mains_in_one_process(tmp_path, [
        [*base, "--features", "extended", "--out", "a.pt"],
        [*base, "--gat-blocks", "1", "--out", "b.pt"],
        [*base, "--features", "history", "--gat-blocks", "3", "--out", "c.pt"]])
    assert [code for code, _ in seen] == [2, 2, 0], stderr
    said = stderr.strip().splitlines()
    assert said[0].endswith("--features extended differs from the --init model's feature_set "
                            "'history'; leave it out to train the model's network"), said
    assert "--gat-blocks 1 differs from the --init model's gat_blocks 3" in said[1], said
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.csv", "c.png", "c.pt"]


def test_train_refuses_flags_that_do_not_apply_and_seeds_it_cannot_use(tmp_path):
    """--nodes and --map-pool are for generated maps, --envs-per-map for trainings over many
    maps or teams; a seed is a non-negative integer below 2**63: each refused by name, before
    torch (they used to be ignored, or end in numpy's and torch's words without the flag)."""
    one_map = ["train", *TINY, "--out", "x.pt"]
    folder = ["train", "--maps-dir", str(Path(load_map("strip").source).parent), "--robots", "2",
              *TINY[4:], "--out", "x.pt"]
    lines = [[*one_map, "--nodes", "10-20"], [*one_map, "--map-pool", "8"],
             [*one_map, "--envs-per-map", "2"], [*folder, "--nodes", "10-20"],
             [*folder, "--map-pool", "8"], [*one_map, "--seed", "-1"],
             [*one_map, "--seed", str(10 ** 22)], [*one_map, "--seed", str(2 ** 63)]]
    seen, stderr = _mains_in_one_process(tmp_path, lines)
    assert seen == [(2, False)] * len(lines), stderr
    said = stderr.strip().splitlines()
    assert len(said) == len(lines), stderr
    for line, flag in zip(said, ("--nodes", "--map-pool", "--envs-per-map", "--nodes",
                                 "--map-pool", "--seed", "--seed", "--seed")):
        assert flag in line, line
    assert list(tmp_path.iterdir()) == []


def test_train_help_says_episodes_round_up_to_whole_batches(tmp_path):
    proc = _patrol("train", "--help")
    assert proc.returncode == 0
    assert "rounded up to a multiple of --envs" in " ".join(proc.stdout.split())


def test_a_resume_finds_its_maps_folder_by_content(tmp_path):
    """A maps folder is the checkpoint's when it holds the same files with the same graphs,
    whatever its path; one with a file overwritten by another graph, or renamed (a file's name
    is its family in the log, and episodes draw the files in name order), is refused (the
    folder's path alone used to decide)."""
    strip = Path(load_map("strip").source).read_text()
    other = strip.replace("[0, 1, 5]", "[0, 1, 6]", 1)  # another graph
    folders = {"first": {"a": strip, "b": other}, "moved": {"a": strip, "b": other},
               "overwritten": {"a": strip, "b": strip}, "renamed": {"a": strip, "c": other}}
    for folder, files in folders.items():
        (tmp_path / folder).mkdir()
        for name, text in files.items():
            (tmp_path / folder / f"{name}.yaml").write_text(text)
    flags = ["--robots", "2", *TINY[4:], "--out", "c.pt"]
    resume = [*flags, "--resume", "c.pt", "--episodes", "4"]
    seen, stderr = _mains_in_one_process(tmp_path, [["train", "--maps-dir", "first", *flags],
                                                    ["train", "--maps-dir", "moved", *resume]])
    assert [code for code, _ in seen] == [0, 0], stderr
    assert read_checkpoint(tmp_path / "c.pt")["train"]["episodes"] == 4
    kept = (tmp_path / "c.pt").read_bytes()
    seen, stderr = _mains_in_one_process(tmp_path, [
        ["train", "--maps-dir", folder, *resume, "--episodes", "6"]
        for folder in ("overwritten", "renamed")])
    assert [code for code, _ in seen] == [2, 2], stderr
    said = stderr.strip().splitlines()
    assert len(said) == 2 and all("does not hold the maps the checkpoint was trained on" in line
                                  for line in said), stderr
    assert (tmp_path / "c.pt").read_bytes() == kept
