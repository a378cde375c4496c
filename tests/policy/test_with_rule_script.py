"""experiments/universal/dense_temperature_distilled/with_rule.py: the bundled weights with a
dense-team default temperature, and nothing else changed."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from patrol_policy.inference_model import read_inference_model
from patrol_policy.plugin import MODELS_DIR, default_temperature

SCRIPT = (Path(__file__).resolve().parents[2] / "experiments" / "universal"
          / "dense_temperature_distilled" / "with_rule.py")


def _script(*args):
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], capture_output=True,
                          text=True, timeout=300)


def test_the_rule_is_stored_and_the_weights_and_other_defaults_are_the_bundled_ones(tmp_path):
    out = tmp_path / "dense.npz"
    proc = _script("--model", "universal", "--below", "30:4", "--below", "12:8", "--out", out)
    assert proc.returncode == 0, proc.stderr
    _, weights, meta = read_inference_model(out)
    _, bundled, bundled_meta = read_inference_model(MODELS_DIR / "universal.npz")
    assert meta.pop("temperature_below") == [[12.0, 8.0], [30.0, 4.0]]  # sorted by R
    bundled_meta.pop("temperature_below", None)  # a rule the bundled file has is replaced
    assert meta.pop("command") == (bundled_meta.pop("command") + " ; python experiments/"
                                   "universal/dense_temperature_distilled/with_rule.py --model "
                                   f"universal --below 30:4 --below 12:8 --out {out}")
    assert meta == bundled_meta
    assert weights.keys() == bundled.keys()
    assert all(np.array_equal(weights[k], bundled[k]) for k in weights)
    meta["temperature_below"] = [[12.0, 8.0], [30.0, 4.0]]
    assert default_temperature(meta, 10.0) == (8.0, 12.0)
    assert default_temperature(meta, 20.0) == (4.0, 30.0)
    assert default_temperature(meta, 30.0) == (bundled_meta["temperature"], None)  # R not below


@pytest.mark.parametrize("below", [["--below", "0:4"], ["--below", "31:4", "--below", "31:8"],
                                   ["--below", "31"]])
def test_bad_input_is_refused_in_one_line_and_writes_nothing(tmp_path, below):
    from policy_support import assert_refused

    assert_refused(_script("--model", "universal", *below, "--out", tmp_path / "x.npz"))
    assert_refused(_script("--model", "nosuch", "--below", "31:4", "--out", tmp_path / "x.npz"))
    assert not list(tmp_path.iterdir())
