"""Inference model files (.npz): the bundled ones match their model files, gat_mat decodes them
without torch and exactly as from the model file, `patrol export` writes them, and bad files
give one line."""

import json
import os
import stat
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

from patrol_sim.evaluation import resolve_policies, run_one
from patrol_sim.maps import load_map
from patrol_sim.policy import PolicyError

from patrol_policy.checkpoint import load_model, save_checkpoint
from patrol_policy.inference_model import (InferenceModelError, read_inference_model,
                                           save_inference_model)
from patrol_policy.plugin import MODELS_DIR, bundled_models, load_cached

from policy_support import make_net

PATROL = str(Path(sys.executable).parent / "patrol")  # the console script


def _run(spec, patrol_map, robots, seed=3, steps=400):
    return run_one(patrol_map, robots, resolve_policies([spec])[0], seed, steps)


@pytest.mark.parametrize("name", bundled_models())
def test_each_bundled_model_ships_its_inference_file_with_the_same_weights_and_metadata(name):
    net, meta = load_model(MODELS_DIR / f"{name}.pt")
    cfg, weights, stored = read_inference_model(MODELS_DIR / f"{name}.npz")
    assert cfg == net.cfg
    state = net.state_dict()
    assert set(weights) == set(state)
    for key, tensor in state.items():  # the same float32 numbers, bit for bit
        assert weights[key].dtype == np.float32
        assert np.array_equal(weights[key], tensor.numpy()), key
    assert stored == json.loads(json.dumps(meta))  # JSON turns tuples into lists, nothing else


def test_a_bundled_model_decodes_without_torch_as_its_model_file_does(tmp_path, irregular):
    """In a fresh process (no torch imported by the test), the default model of irregular / 4
    and the universal one on a map with no per-map model; the same runs through a copy of the
    .pt, which goes through torch."""
    cumberland = Path(__file__).resolve().parents[1] / "data/patrolling_sim_maps/cumberland.graph"
    script = textwrap.dedent(f"""
        import json, sys
        from patrol_sim.evaluation import resolve_policies, run_one
        from patrol_sim.maps import load_map
        out = []
        for where, robots, spec in (("irregular", 4, "gat_mat"),
                                    ({str(cumberland)!r}, 2, "gat_mat:model=universal")):
            r = run_one(load_map(where), robots, resolve_policies([spec])[0], 3, 400)
            out.append([r.metrics.agi, r.metrics.entropy])
        print(json.dumps({{"torch": "torch" in sys.modules, "runs": out}}))
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.splitlines()[-1])
    assert result["torch"] is False
    for name, where, robots, (agi, entropy) in zip(
            ("irregular_n4", "universal"), (irregular, load_map(str(cumberland))), (4, 2),
            result["runs"]):
        copy = tmp_path / f"{name}.pt"  # outside the bundle: read as the model file
        copy.write_bytes((MODELS_DIR / f"{name}.pt").read_bytes())
        through_torch = _run(f"gat_mat:model={copy}", where, robots)
        assert (through_torch.metrics.agi, through_torch.metrics.entropy) == (agi, entropy)


def test_export_writes_an_inference_file_that_decodes_like_the_model_file(tmp_path, grid):
    net = make_net("history", seed=7, gat_blocks=2, global_blocks=1)
    with torch.no_grad():
        for p in net.parameters():
            p.add_(torch.randn_like(p) * 0.2)
    model = tmp_path / "m.pt"
    save_checkpoint(model, net, {"map": "grid", "robots": 3, "temperature": 0.7,
                                 "temperature_below": [[40.0, 2.0]]})
    out = tmp_path / "sub" / "m.npz"
    old = os.umask(0o022)
    try:
        proc = subprocess.run([PATROL, "export", "--model", str(model), "--out", str(out)],
                              capture_output=True, text=True, timeout=120)
    finally:
        os.umask(old)
    assert proc.returncode == 0, proc.stderr
    assert f"wrote {out}" in proc.stdout
    assert stat.S_IMODE(out.stat().st_mode) == 0o644  # as open() makes it, not mkstemp's 0600
    assert stat.S_IMODE(model.stat().st_mode) == 0o644  # the model file too
    cfg, _, meta = read_inference_model(out)
    assert cfg == net.cfg and meta["temperature_below"] == [[40.0, 2.0]]
    a, b = _run(f"gat_mat:model={model}", grid, 3), _run(f"gat_mat:model={out}", grid, 3)
    assert a.metrics.agi == b.metrics.agi and a.metrics.entropy == b.metrics.entropy
    assert [p.stem for p in out.parent.iterdir()] == ["m"]  # no temporary file left behind


@pytest.mark.parametrize("args,expect", [
    (["--model", "missing.pt", "--out", "x.npz"], "model file 'missing.pt' does not exist"),
    (["--model", "nothing_n9", "--out", "x.npz"], "no bundled model named 'nothing_n9'"),
    (["--model", "universal", "--out", "x.pt"], "--out must name a .npz file"),
    (["--model", "a.npz", "--out", "x.npz"], "--model must be a model file (.pt)"),
    (["--model", "universal", "--out", "taken.npz"], "cannot write taken.npz: it is a directory"),
])
def test_export_bad_input_exits_2_with_one_line(tmp_path, args, expect):
    (tmp_path / "taken.npz").mkdir()
    proc = subprocess.run([PATROL, "export", *args], capture_output=True, text=True,
                          cwd=tmp_path, timeout=120)
    assert proc.returncode == 2 and expect in proc.stderr, proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr
    assert [p.name for p in tmp_path.iterdir()] == ["taken.npz"]


def _rewrite(source: Path, target: Path, change) -> None:
    """`target`: the archive `source` with `change(arrays)` applied."""
    with np.load(source, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    change(arrays)
    with open(target, "wb") as f:
        np.savez(f, **arrays)


def test_a_damaged_or_foreign_inference_file_is_one_line(tmp_path, grid):
    good = MODELS_DIR / "grid_n3.npz"
    edited = tmp_path / "edited.npz"  # one weight changed, the digest not
    _rewrite(good, edited, lambda a: a.__setitem__(
        "weights/value_head.2.bias", a["weights/value_head.2.bias"] + 1))
    text = tmp_path / "text.npz"
    text.write_text("not an archive\n")
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, x=np.zeros(3))
    newer = tmp_path / "newer.npz"
    _rewrite(good, newer, lambda a: a.__setitem__("version", np.array(2)))
    pickled = tmp_path / "pickled.npz"  # an object array would need pickle to read
    _rewrite(good, pickled, lambda a: a.__setitem__("meta", np.array([{"a": 1}], dtype=object)))
    for path, expect in ((edited, "do not match their digest"),
                         (text, "is not a readable inference model"),
                         (foreign, "is not a gat_mat inference model"),
                         (newer, "has inference version 2"),
                         (pickled, "is not a readable inference model"),
                         (tmp_path / "gone.npz", "does not exist")):
        with pytest.raises(PolicyError) as err:
            _run(f"gat_mat:model={path}", grid, 3)
        message = str(err.value)
        assert expect in message and str(path) in message and "\n" not in message, message
    with pytest.raises(InferenceModelError, match="ends in .npz"):
        save_inference_model(tmp_path / "x.pt", read_inference_model(good)[0], {}, {})


def _transposed(weights, name):
    weights[name] = weights[name].T.copy()


@pytest.mark.parametrize("damage, expect", [
    (lambda w: w.pop("blocks.0.W.weight"), "it lacks weights 'blocks.0.W"),
    # decoder and critic weights are first read at a decision: found on reading all the same
    (lambda w: w.pop("q_final.weight"), "it lacks weights 'q_final"),
    (lambda w: w.pop("ln_buf.weight"), "it lacks weights 'ln_buf"),
    (lambda w: w.pop("value_head.2.weight"), "it lacks weights 'value_head.2"),
    (lambda w: _transposed(w, "context.weight"), "does not fit its network ("),
    (lambda w: w.__setitem__("embed.weight", w["embed.weight"][:, :-1]),
     "does not fit its network ("),
])
def test_weights_that_do_not_fit_the_network_are_one_line_on_reading(tmp_path, damage, expect):
    cfg, weights, meta = read_inference_model(MODELS_DIR / "grid_n3.npz")
    damage(weights)
    path = tmp_path / "short.npz"
    save_inference_model(path, cfg, weights, meta)  # a consistent digest over unfit weights
    with pytest.raises(PolicyError, match="does not fit its network") as err:
        load_cached(path)
    message = str(err.value)
    assert expect in message and str(path) in message and "\n" not in message, message
    assert zipfile.is_zipfile(path)


def test_calibrate_reads_and_writes_inference_files(tmp_path):
    source = tmp_path / "u.npz"
    source.write_bytes((MODELS_DIR / "universal.npz").read_bytes())
    base = [PATROL, "calibrate", "--map", "grid", "--robots", "3", "--model", str(source),
            "--runs", "1", "--steps", "150", "--temperature", "0.5,4", "--no-progress"]
    out = tmp_path / "cal.npz"
    proc = subprocess.run([*base, "--out", str(out)], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    _, weights, meta = read_inference_model(out)
    said = float(proc.stdout.split("runs at temperature ")[1].split(",")[0])
    assert meta["temperature"] == said and said in (0.5, 4.0)
    assert meta["calibration"]["map"] == "grid" and meta["calibration"]["robots"] == 3
    assert all(np.array_equal(v, read_inference_model(source)[1][k]) for k, v in weights.items())
    refused = subprocess.run([*base, "--out", str(tmp_path / "cal.pt")], capture_output=True,
                             text=True, timeout=120)
    assert refused.returncode == 2 and "write --out as .npz" in refused.stderr
    assert not (tmp_path / "cal.pt").exists()


def test_training_refuses_an_inference_file_in_one_line(tmp_path):
    source = tmp_path / "u.npz"
    source.write_bytes((MODELS_DIR / "universal.npz").read_bytes())
    proc = subprocess.run([PATROL, "train", "--map", "grid", "--robots", "3", "--init",
                           str(source), "--out", str(tmp_path / "x.pt")], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2 and "is an inference file" in proc.stderr, proc.stderr
    assert proc.stderr.strip().count("\n") == 0 and not (tmp_path / "x.pt").exists()
