"""The IPPO example (examples/ippo_strip.py) in its reduced form: it trains, writes its curve
and evaluation, and its policy ends better than it started on the held-out seeds."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.timeout(240)
def test_ippo_example_quick_mode_learns(tmp_path):
    out = tmp_path / "ippo"
    r = subprocess.run([sys.executable, str(REPO / "examples" / "ippo_strip.py"), "--quick",
                        "--out", str(out)], capture_output=True, text=True, timeout=230)
    assert r.returncode == 0, r.stderr[-2000:]
    assert (out / "curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = list(csv.DictReader((out / "curve.csv").open()))
    summary = json.loads((out / "eval.json").read_text())
    assert len(rows) == summary["updates"] and int(rows[-1]["decisions"]) == summary["decisions"]
    seeds = summary["eval_seeds"]
    for name in ("learned_start", "learned", "greedy", "random"):
        assert len(summary[name]["agi"]) == len(seeds)
    # the same held-out seeds before and after training: a clear gain, not noise
    start, end = summary["learned_start"]["agi_mean"], summary["learned"]["agi_mean"]
    assert end < 0.9 * start, (start, end)
    first = sum(float(r["train_agi"]) for r in rows[:3]) / 3
    last = sum(float(r["train_agi"]) for r in rows[-3:]) / 3
    assert last < first, (first, last)
