"""Evaluation and the `patrol` command (issue 2 item 6, DESIGN.md §8), end to end through the
installed console script: the table, summary.json, runs.jsonl, --trace, the box plots, seeds,
every bad input of issue 2 (exit 2, one line, no traceback, nothing written) and the map
commands."""

from __future__ import annotations

import json
import os
import re
import statistics
import subprocess
from pathlib import Path

import pytest

from core_support import PATROL, run_patrol
from patrol_sim.cli import first_line
from patrol_sim.maps import load_map
from patrol_sim.metrics import metrics_from_intervals

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
RUN_KEYS = {"map", "robots", "policy", "params", "seed", "steps", "start_nodes", "agi", "entropy",
            "worst_idleness", "mean_interval", "intervals"}


def assert_png(path):
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC and len(data) > 1000
    # IHDR: width and height of a real image
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert width > 100 and height > 100


@pytest.fixture(scope="module")
def eval_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("eval") / "res"
    r = run_patrol("eval", "--map", "grid", "--robots", "3", "--policy", "greedy", "--policy",
                   "cbls", "--policy", "cbls:lookahead_weight=0.5", "--runs", "3", "--steps", "400", "--seed", "5",
                   "--out", out, "--trace", "--no-progress", cwd=tmp_path_factory.mktemp("cwd"))
    return r, out


def test_eval_prints_the_table(eval_run):
    r, _ = eval_run
    assert r.returncode == 0, r.stderr
    assert "Traceback" not in r.stderr
    lines = r.stdout.splitlines()
    header = next(line for line in lines if line.startswith("policy"))
    assert "AGI" in header and "H_G" in header and "worst idleness" in header
    for label in ("greedy", "cbls", "cbls:lookahead_weight=0.5"):
        row = next(line for line in lines if line.startswith(label + " "))
        assert len(re.findall(r"[0-9.]+ ± [0-9.]+", row)) == 3


def test_eval_runs_jsonl(eval_run):
    _, out = eval_run
    grid = load_map("grid")
    records = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    assert len(records) == 9
    assert [(r["policy"], r["seed"]) for r in records] == [
        ("greedy", 5), ("greedy", 6), ("greedy", 7), ("cbls", 5), ("cbls", 6), ("cbls", 7),
        ("cbls", 5), ("cbls", 6), ("cbls", 7)]
    for rec in records:
        assert RUN_KEYS <= set(rec)
        assert rec["map"] == "grid" and rec["robots"] == 3 and rec["steps"] == 400
        assert len(rec["start_nodes"]) == 3 and len(set(rec["start_nodes"])) == 3
        assert all(0 <= s < 25 for s in rec["start_nodes"])
        assert len(rec["intervals"]) == grid.num_patrol
        # the intervals alone reproduce the metrics
        m = metrics_from_intervals(rec["intervals"], rec["steps"])
        assert rec["agi"] == pytest.approx(m.agi, abs=1e-9)
        assert rec["entropy"] == pytest.approx(m.entropy, abs=1e-9)
        assert rec["worst_idleness"] == m.worst_idleness
        visits = rec["visits"]
        assert visits == sorted(visits, key=lambda v: v[0])
        assert all(1 <= t <= 400 and 0 <= robot < 3 and 0 <= v < 25 for t, robot, v in visits)
        # every node's intervals are the gaps between its distinct visit times (from t = 0)
        for v in range(grid.num_patrol):
            times = sorted({t for t, _, node in visits if node == v})
            assert rec["intervals"][v] == [b - a for a, b in zip([0] + times, times)]
        # each robot moves along action edges from its start node
        for robot in range(3):
            path = [rec["start_nodes"][robot]] + [v for _, rr, v in visits if rr == robot]
            assert all(grid.is_neighbour(a, b) for a, b in zip(path, path[1:]))
    assert records[3]["params"]["lookahead_weight"] == 0.25
    assert records[6]["params"]["lookahead_weight"] == 0.5
    # the same seed gives every policy the same start nodes
    assert [r["start_nodes"] for r in records[:3]] == [r["start_nodes"] for r in records[3:6]]
    assert [r["start_nodes"] for r in records[:3]] == [r["start_nodes"] for r in records[6:]]
    # a parameter changes the trajectory
    assert records[3]["visits"] != records[6]["visits"]


def test_eval_summary_json(eval_run):
    _, out = eval_run
    summary = json.loads((out / "summary.json").read_text())
    records = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    assert summary["inputs"]["map"] == "grid" and summary["inputs"]["runs"] == 3
    assert summary["inputs"]["seed"] == 5 and summary["inputs"]["steps"] == 400
    assert list(summary["policies"]) == ["greedy", "cbls", "cbls:lookahead_weight=0.5"]
    for label, recs in (("greedy", records[:3]), ("cbls", records[3:6]),
                        ("cbls:lookahead_weight=0.5", records[6:])):
        entry = summary["policies"][label]
        for key in ("agi", "entropy", "worst_idleness"):
            values = [r[key] for r in recs]
            assert entry[key]["mean"] == pytest.approx(statistics.fmean(values))
            assert entry[key]["std"] == pytest.approx(statistics.stdev(values))


def test_eval_box_plots_are_pngs(eval_run):
    _, out = eval_run
    assert_png(out / "agi.png")
    assert_png(out / "entropy.png")
    assert sorted(p.name for p in out.iterdir()) == ["agi.png", "entropy.png", "runs.jsonl",
                                                     "summary.json"]


def test_eval_team_runs_one_spec_per_robot(patrol, tmp_path):
    from patrol_sim.engine import Engine, run_episode
    from patrol_sim.policy import make_policy

    team = "greedy;cbls:lookahead_weight=0.5;random"
    out = tmp_path / "res"
    r = patrol("eval", "--map", "grid", "--robots", "3", "--policy", "cbls", "--team", team,
               "--team", "cbls;cbls;cbls", "--runs", "2", "--steps", "300", "--seed", "4",
               "--out", out, "--no-progress")
    assert r.returncode == 0, r.stderr
    for label in ("cbls", team, "cbls;cbls;cbls"):
        assert any(line.startswith(label + " ") for line in r.stdout.splitlines()), r.stdout
    records = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    cbls, mixed, all_cbls = records[0:2], records[2:4], records[4:6]
    # the runs' keys are those of `patrol launch` with one --policy per robot
    for k, rec in enumerate(mixed):
        assert RUN_KEYS | {"policies"} <= set(rec)
        assert rec["policy"] == "mixed" and rec["policies"] == ["greedy", "cbls", "random"]
        assert sorted(rec["params"]) == ["0", "1", "2"]
        assert rec["params"]["1"]["lookahead_weight"] == 0.5
        m = metrics_from_intervals(rec["intervals"], 300)
        assert rec["agi"] == pytest.approx(m.agi, abs=1e-9)
        # the same team put together by hand: robot r runs spec r with its own stream
        grid = load_map("grid")
        engine = Engine(grid, 3, seed=4 + k, steps=300)
        hand = run_episode(engine, [make_policy("greedy", grid, 0, 3, 4 + k),
                                    make_policy("cbls", grid, 1, 3, 4 + k, {"lookahead_weight": 0.5}),
                                    make_policy("random", grid, 2, 3, 4 + k)], "mixed")
        assert (hand.intervals, hand.start_nodes) == (rec["intervals"], rec["start_nodes"])
        assert rec["start_nodes"] == cbls[k]["start_nodes"]
        assert rec["intervals"] != cbls[k]["intervals"]
    # a team whose robots all run one policy is that policy
    assert all_cbls == cbls
    summary = json.loads((out / "summary.json").read_text())
    assert list(summary["policies"]) == ["cbls", team, "cbls;cbls;cbls"]
    assert summary["policies"][team]["policy"] == "mixed"


def test_eval_with_jobs_writes_the_runs_of_one_process(eval_run, patrol, tmp_path):
    """--jobs 2 runs the batch in two worker processes; every run is seeded, so runs.jsonl
    (in its order) and summary.json are those of the serial batch, a team included."""
    args = ["eval", "--map", "grid", "--robots", "3", "--policy", "greedy", "--policy", "cbls",
            "--policy", "cbls:lookahead_weight=0.5", "--runs", "3", "--steps", "400", "--seed", "5",
            "--trace", "--no-progress"]
    r = patrol(*args, "--jobs", "2", "--out", tmp_path / "par", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    _, serial = eval_run
    assert (tmp_path / "par" / "runs.jsonl").read_text() == (serial / "runs.jsonl").read_text()
    assert json.loads((tmp_path / "par" / "summary.json").read_text()) == \
        json.loads((serial / "summary.json").read_text())
    team = ["eval", "--map", "grid", "--robots", "3", "--team", "greedy;cbls;random", "--runs", "2",
            "--steps", "300", "--no-progress"]
    one = patrol(*team, "--out", tmp_path / "t1", cwd=tmp_path)
    two = patrol(*team, "--jobs", "3", "--out", tmp_path / "t2", cwd=tmp_path)
    assert one.returncode == two.returncode == 0, (one.stderr, two.stderr)
    assert (tmp_path / "t1" / "runs.jsonl").read_text() == (tmp_path / "t2" / "runs.jsonl").read_text()


def test_run_k_uses_seed_plus_k(eval_run, patrol, tmp_path):
    _, out = eval_run
    records = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    r = patrol("eval", "--map", "grid", "--robots", "3", "--policy", "greedy", "--runs", "1",
               "--steps", "400", "--seed", "7", "--out", tmp_path / "one", "--trace",
               "--no-progress")
    assert r.returncode == 0, r.stderr
    (single,) = [json.loads(line) for line in (tmp_path / "one" / "runs.jsonl").read_text().splitlines()]
    assert single == records[2]  # run 2 of the batch with seed 5


def test_eval_with_a_yaml_map_path_and_fixed_starts(patrol, write_map, tmp_path):
    path = write_map({"name": "tri", "nodes": {0: [0, 0], 1: [3, 0], 2: [0, 4]},
                      "edges": [[0, 1], [1, 2], [2, 0]]})
    r = patrol("eval", "--map", path, "--robots", "2", "--policy", "cyclic", "--runs", "2",
               "--steps", "50", "--start-nodes", "2,0", "--out", tmp_path / "o", "--no-progress")
    assert r.returncode == 0, r.stderr
    recs = [json.loads(line) for line in (tmp_path / "o" / "runs.jsonl").read_text().splitlines()]
    assert [rec["start_nodes"] for rec in recs] == [[2, 0], [2, 0]]
    assert recs[0]["map"] == "tri" and "visits" not in recs[0]


# -- bad input -----------------------------------------------------------------------------------------
GOOD = ["--map", "grid", "--robots", "3", "--runs", "1", "--steps", "20", "--no-progress"]


def with_flag(flag, value):
    args = list(GOOD)
    if flag in args:
        args[args.index(flag) + 1] = value
    else:
        args += [flag, value]
    return args


BAD_INPUTS = {
    "unknown map": with_flag("--map", "atlantis"),
    "missing map file": with_flag("--map", "/nonexistent/m.yaml"),
    "unknown policy": GOOD + ["--policy", "tabu"],
    "bad policy param": GOOD + ["--policy", "cbls:foo=1"],
    "bad policy value": GOOD + ["--policy", "cbls:lookahead_weight=high"],
    "bad policy spec": GOOD + ["--policy", "cbls:lookahead_weight"],
    "cbls clip range": GOOD + ["--policy", "cbls:min_count=3"],
    "same policy twice": GOOD + ["--policy", "greedy", "--policy", "greedy"],
    "robots 0": with_flag("--robots", "0"),
    "robots negative": with_flag("--robots", "-2"),
    "robots > patrol nodes": with_flag("--robots", "26"),
    "robots not a number": with_flag("--robots", "three"),
    "steps 0": with_flag("--steps", "0"),
    "steps negative": with_flag("--steps", "-5"),
    "runs 0": with_flag("--runs", "0"),
    "negative bin width": with_flag("--entropy-bin", "-1"),
    "zero bin width": with_flag("--entropy-bin", "0"),
    "bad order": with_flag("--order", "fifo"),
    "seed not an int": with_flag("--seed", "x"),
    "seed negative": with_flag("--seed", "-1"),
    "start nodes repeated": with_flag("--start-nodes", "1,1,2"),
    "start nodes out of range": with_flag("--start-nodes", "0,1,25"),
    "start nodes count": with_flag("--start-nodes", "0,1"),
    "start nodes not ints": with_flag("--start-nodes", "a,b,c"),
    "start nodes with an empty item": with_flag("--start-nodes", "0,,5"),
    # integers are ASCII decimal digits, as attack durations are (int() takes all of these)
    "start nodes with a sign": with_flag("--start-nodes", "+0,1,2"),
    "start nodes with spaces": with_flag("--start-nodes", "0, 1, 2"),
    "start nodes in Arabic-Indic digits": with_flag("--start-nodes", "\u0660,1,2"),
    "robots in Arabic-Indic digits": with_flag("--robots", "\u0663"),
    "steps with an underscore": with_flag("--steps", "2_0"),
    "seed with a sign": with_flag("--seed", "+5"),
    "team of another size": GOOD + ["--team", "greedy;cbls"],
    "team with an empty spec": GOOD + ["--team", "greedy;;cbls"],
    "team with an unknown policy": GOOD + ["--team", "greedy;tabu;cbls"],
    "same team twice": GOOD + ["--team", "greedy;cbls;random", "--team", "greedy;cbls;random"],
    "jobs 0": with_flag("--jobs", "0"),
    "jobs not a number": with_flag("--jobs", "all"),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input_exit_2_one_line_nothing_written(patrol, tmp_path, case):
    out = tmp_path / "out"
    r = patrol("eval", *BAD_INPUTS[case], "--out", out, cwd=tmp_path)
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr and "error" in lines[0]
    assert not out.exists() or not any(out.iterdir())


@pytest.mark.parametrize("command, prog", [([], "patrol"), (["map"], "patrol map")])
def test_a_missing_subcommand_is_one_line_on_stderr(patrol, tmp_path, command, prog):
    r = patrol(*command, cwd=tmp_path)
    assert r.returncode == 2 and r.stdout == "", r.stdout  # not the whole help
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{prog}: error: ") and "required" in lines[0]


@pytest.mark.parametrize("command, prog", [
    (["eval", *GOOD, "--map-bogus"], "patrol eval"),
    (["map", "generate", "--family", "ring", "--nodes", "12", "--out", "m.yaml", "--map-bogus"],
     "patrol map generate"),
])
def test_an_unrecognized_argument_is_reported_by_its_command(patrol, tmp_path, command, prog):
    r = patrol(*command, cwd=tmp_path)
    assert r.returncode == 2
    assert r.stderr.strip() == f"{prog}: error: unrecognized arguments: --map-bogus"
    assert not any(tmp_path.iterdir())


def test_integer_flags_still_take_leading_zeros_and_negative_seeds_are_refused(patrol, tmp_path):
    """ASCII digits only, but written as any decimal: '007' is 7."""
    r = patrol("eval", *with_flag("--start-nodes", "00,01,2"), "--seed", "007", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    r = patrol("bound", "--map", "grid", "--robots", "03", "--steps", "0100", cwd=tmp_path)
    assert r.returncode == 0 and "3 robots, T = 100" in r.stdout, r.stderr


def test_an_empty_out_is_refused_not_a_run_that_writes_nothing(patrol, tmp_path):
    for command in (["eval", *GOOD], ["map", "generate", "--family", "ring", "--nodes", "12"]):
        r = patrol(*command, "--out", "", cwd=tmp_path)
        assert r.returncode == 2 and "--out: must not be empty" in r.stderr, (command, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("doc", [
    "nodes: {0: [0, 0], 1: [1, 0]\n",                                  # invalid YAML
    "nodes: {0: [0, 0], 1: [1, 0]}\nedges: [[0, 1, -1]]\n",            # bad length
    "nodes: {0: [0, 0], 1: [1, 0], 2: [5, 5]}\nedges: [[0, 1]]\n",     # isolated node
])
def test_malformed_map_file_on_the_cli(patrol, write_map, tmp_path, doc):
    path = write_map(doc, "broken.yaml")
    out = tmp_path / "out"
    r = patrol("eval", "--map", path, "--robots", "1", "--steps", "5", "--runs", "1",
               "--out", out, "--no-progress")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    (line,) = r.stderr.strip().splitlines()
    assert str(path) in line
    assert not out.exists()


def test_malformed_graph_file_on_the_cli(patrol, tmp_path):
    path = tmp_path / "broken.graph"
    path.write_text("3 100 100 0.5 0 0\n0 1 1\n")
    r = patrol("bound", "--map", path, "--robots", "1")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    (line,) = r.stderr.strip().splitlines()
    assert str(path) in line and "truncated" in line


def test_map_that_is_a_directory(patrol, tmp_path):
    (tmp_path / "d.yaml").mkdir()
    r = patrol("bound", "--map", tmp_path / "d.yaml", "--robots", "1")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("make", ["under a file", "is a file"])
def test_unwritable_output_dir(patrol, tmp_path, make):
    blocker = tmp_path / "plain.txt"
    blocker.write_text("x")
    out = blocker / "res" if make == "under a file" else blocker
    r = patrol("eval", *GOOD, "--out", out, cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    (line,) = r.stderr.strip().splitlines()
    assert "output directory" in line and "Traceback" not in r.stderr
    assert blocker.read_text() == "x"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plain.txt"]


@pytest.mark.parametrize("command, taken", [
    (["eval", *GOOD, "--out", "res"], "res/entropy.png"),
    (["eval", *GOOD, "--out", "res"], "res/summary.json"),
    (["map", "generate", "--family", "ring", "--nodes", "12", "--out", "m.yaml"], "m.yaml"),
    (["map", "draw", "grid", "--out", "m.png"], "m.png"),
])
def test_a_directory_where_a_result_file_goes_is_one_line_before_the_work(patrol, tmp_path,
                                                                         command, taken):
    (tmp_path / taken).mkdir(parents=True)
    r = patrol(*command, cwd=tmp_path)
    assert r.returncode == 2, (r.stdout, r.stderr)
    prog = " ".join(["patrol", *command[:2 if command[0] == "map" else 1]])
    assert r.stderr.strip().splitlines() == [
        f"{prog}: error: cannot write {taken}: it is a directory"], r.stderr
    assert r.stdout == ""  # refused before the runs, whose table it would print
    written = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*"))
    assert written == sorted({taken, *(str(q) for q in Path(taken).parents if str(q) != ".")})


def test_first_line_of_an_error_is_one_short_line_cut_at_a_word():
    assert first_line(ValueError("short\nsecond line")) == "short"
    assert first_line(KeyError()) == "KeyError"
    long = ValueError("Weights only load failed. In PyTorch 2.6, we changed the default value")
    assert first_line(long, 40) == "Weights only load failed. In PyTorch…"


def test_eval_whose_reader_leaves_early_still_writes_its_results(tmp_path):
    """`patrol eval … --out DIR | head -1`: the pipe closes before the tables are printed."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.Popen([str(PATROL), "eval", *GOOD, "--policy", "greedy", "--policy",
                             "cbls", "--out", "res"], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader is gone before the first line
    stderr = proc.communicate(timeout=120)[1].decode()
    assert proc.returncode == 0, stderr
    assert "Broken pipe" not in stderr and "Traceback" not in stderr, stderr
    summary = json.loads((tmp_path / "res" / "summary.json").read_text())
    assert sorted(summary["policies"]) == ["cbls", "greedy"]
    assert sorted(p.name for p in (tmp_path / "res").iterdir()) == [
        "agi.png", "entropy.png", "runs.jsonl", "summary.json"]


def test_bound_and_map_draw_bad_input(patrol, tmp_path):
    for args in (["bound", "--map", "grid", "--robots", "40"],
                 ["bound", "--map", "grid", "--robots", "0"],
                 ["bound", "--map", "nowhere", "--robots", "1"],
                 ["bound", "--map", "grid", "--robots", "3", "--steps", "10000001"],  # (it ran out of memory)
                 ["map", "draw", "grid", "--out", str(tmp_path / "x.txt")],
                 ["map", "draw", "nowhere", "--out", str(tmp_path / "x.png")],
                 ["map", "draw", "grid", "--out", str(tmp_path / "plain.txt" / "x.png")],
                 ["nosuchcommand"]):
        if "plain.txt" in " ".join(args):
            (tmp_path / "plain.txt").write_text("x")
        r = patrol(*args, cwd=tmp_path)
        assert r.returncode == 2, (args, r.stderr)
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, args
    assert not (tmp_path / "x.png").exists() and not (tmp_path / "x.txt").exists()


# -- map commands ---------------------------------------------------------------------------------------
def test_patrol_maps_lists_counts_and_decisions_as_the_readme_shows_them(patrol, tmp_path):
    r = patrol("maps", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    rows = [re.split(r"\s{2,}", line.strip()) for line in r.stdout.splitlines()]
    listed = {row[0]: row[1:] for row in rows[1:]}
    # nodes, corridor edges, patrol nodes, action edges, paper team, how robots decide
    assert listed["strip"] == ["24", "23", "24", "23", "2", "synchronous (all edges 5)"]
    assert listed["grid"] == ["25", "37", "25", "37", "3", "synchronous (all edges 9)"]
    assert listed["irregular"] == ["34", "39", "20", "27", "4", "asynchronous"]
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    table = readme.split("`patrol maps` lists the paper's three maps:", 1)[1].split("\n\n")[1]
    shown = [[c.strip() for c in line.strip("|").split("|")] for line in table.splitlines()]
    assert shown[0] == rows[0] and shown[2:] == rows[1:]  # the same columns, rows and order


def test_map_draw_writes_a_png(patrol, tmp_path):
    out = tmp_path / "x.png"
    r = patrol("map", "draw", "grid", "--out", out, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert_png(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.png"]  # no temporary left behind
    r = patrol("map", "draw", "irregular", "--out", "rel.png", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert_png(tmp_path / "rel.png")


def test_core_commands_do_not_load_other_commands_plugins(tmp_path):
    # `patrol maps` must not pay for torch, which only the patrol_policy commands need
    import subprocess
    import sys

    code = ("import sys\nfrom patrol_sim.cli import main\nrc = main(['maps'])\n"
            "assert rc in (0, None), rc\nprint('torch' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().splitlines()[-1] == "False"


def test_a_ctrl_c_that_python_drops_is_not_lost(monkeypatch):
    """Python ignores a KeyboardInterrupt raised in a weakref callback (an import's module lock
    runs one; a training's Ctrl-C once went unheard there). The SIGINT handler run_reporting
    installs remembers it, so `raise_if_interrupted` (a training calls it before each update)
    still ends the command with 130; the next command starts with nothing remembered."""
    import signal
    import sys
    import weakref

    from patrol_sim import cli

    dropped = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: dropped.append(u.exc_type))
    went_on = []

    class Referent:
        pass

    def command():
        obj = Referent()
        ref = weakref.ref(obj, lambda _: cli._on_sigint(signal.SIGINT, None))  # noqa: F841
        del obj  # the callback runs here and its KeyboardInterrupt is dropped
        went_on.append(True)
        cli.raise_if_interrupted()
        return 0

    assert cli.run_reporting(command, "patrol x") == 130
    assert dropped == [KeyboardInterrupt] and went_on == [True]
    assert cli.run_reporting(cli.raise_if_interrupted, "patrol x") == 0
    # a process whose SIGINT is Python's default gets the handler while a command runs
    code = ("import signal, sys; from patrol_sim import cli; "
            "sys.exit(cli.run_reporting(lambda: 7 if signal.getsignal(signal.SIGINT) is cli._on_sigint "
            "else 1, 'x') + 10 * (signal.getsignal(signal.SIGINT) is signal.default_int_handler))")
    assert subprocess.run([sys.executable, "-c", code]).returncode == 17
