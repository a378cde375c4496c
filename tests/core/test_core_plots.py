"""Box plots with long labels: a mixed team's label (one spec per robot) must stay readable."""

from __future__ import annotations

import warnings

from hypothesis import given, strategies as st

from patrol_sim.plots import metric_boxplot, tick_label

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def test_a_team_label_gets_one_line_per_robot_and_long_specs_break_after_a_comma():
    assert tick_label("greedy") == "greedy"
    assert tick_label("greedy;cbls;random") == "greedy;\ncbls;\nrandom"
    assert tick_label("gat_mat:model=universal,temperature=0.5") == \
        "gat_mat:model=universal,\ntemperature=0.5"
    # a piece without a comma is never cut, however long
    assert tick_label("cbls:lookahead_weight=0.5", width=10) == "cbls:lookahead_weight=0.5"


@given(st.text(alphabet="ab=:,;", max_size=80), st.integers(min_value=1, max_value=30))
def test_the_lines_keep_every_character_and_break_only_after_a_comma_or_semicolon(label, width):
    wrapped = tick_label(label, width)
    assert wrapped.replace("\n", "") == label
    lines = wrapped.split("\n")
    for line in lines[:-1]:
        assert line.endswith((",", ";"))
    for line in lines:
        # too long only where one comma-free piece is longer than the width
        pieces = [piece for piece in line.rstrip(",;").split(",") if piece]
        assert len(line) <= width + 1 or len(pieces) <= 1


def test_a_plot_of_twelve_team_labels_lays_out_without_a_warning(tmp_path):
    team = ";".join(f"gat_mat:model=p{r}.pt,temperature=0.3" for r in range(4))
    values = {f"{team}#{k}": [40.0 + k, 41.0 + k, 42.5 + k] for k in range(12)}
    path = tmp_path / "agi.png"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        metric_boxplot(values, "cumberland, N = 4: average global idleness", "AGI (steps)",
                       str(path))
    assert path.read_bytes()[:8] == PNG_MAGIC
