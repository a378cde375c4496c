"""Attack metrics (issue 22, docs/attacks.md): hand-worked traces for both attackers, every tie
rule and null case of the timing attacker, and a brute-force reference written straight from the
definitions (loops over s, v and k, exact fractions) against the fast implementation."""

from __future__ import annotations

import json
import re
import statistics
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core_support import run_patrol
from patrol_sim.attacks import (MIN_LEARNING_OPPORTUNITIES, attack_figures, attacks_record,
                                check_durations, default_durations)


# -- brute-force reference ---------------------------------------------------------------------
def visit_times(intervals):
    """τ_0 = 0, τ_1, …, τ_k of one node."""
    times = [0]
    for d in intervals:
        times.append(times[-1] + d)
    return times


def brute_random(node_intervals, T, d):
    """P_v(d) for each node: caught windows (s, s + d], s = 0 … T − d, counted one by one."""
    if T - d + 1 < 1:
        return None
    out = []
    for ivs in node_intervals:
        tau = visit_times(ivs)[1:]
        caught = sum(1 for s in range(T - d + 1) if any(s < t <= s + d for t in tau))
        out.append(Fraction(caught, T - d + 1))
    return out


def brute_timing(node_intervals, T, d):
    """(timing, (v, k, learning successes, learning opportunities, scoring successes, scoring
    opportunities)) or (None, None) when no plan has 5 learning opportunities."""
    half = T // 2
    plans = []
    for v, ivs in enumerate(node_intervals):
        tau = visit_times(ivs)
        closed = [(tau[j - 1], tau[j]) for j in range(1, len(tau))]
        learning = [b - a for a, b in closed if b <= half]
        if not learning:
            continue
        for k in range(max(learning) + 1):
            opp = sum(1 for x in learning if x > k)
            succ = sum(1 for x in learning if x > k + d)
            if opp >= 5:
                plans.append((Fraction(succ, opp), opp, k, v, succ))
    if not plans:
        return None, None
    frac, opp, k, v, succ = min(plans, key=lambda p: (-p[0], -p[1], p[2], p[3]))
    tau = visit_times(node_intervals[v])
    scoring = [tau[j] - tau[j - 1] for j in range(1, len(tau)) if tau[j - 1] >= half]
    s_opp = sum(1 for x in scoring if x > k)
    s_succ = sum(1 for x in scoring if x > k + d)
    timing = 1 - Fraction(s_succ, s_opp) if s_opp else None
    return timing, (v, k, succ, opp, s_succ, s_opp)


def plan_tuple(plan):
    return (plan.node, plan.wait, plan.learning_successes, plan.learning_opportunities,
            plan.scoring_successes, plan.scoring_opportunities)


def one(intervals, T, d):
    return attack_figures(intervals, T, [d])[d]


# -- random-start attacker, by hand --------------------------------------------------------------
def test_random_attacker_hand_worked():
    # T = 10. Node 0 is visited at 3 and 7: with d = 2 the windows s = 0..8 that hold a visit are
    # s = 1, 2 (visit 3) and s = 5, 6 (visit 7): 4 of 9. Node 1 is visited only at 10: s = 8
    # alone. Node 2 is never visited: 0.
    f = one([[3, 4], [10], []], 10, 2)
    assert f.per_node_random == pytest.approx((4 / 9, 1 / 9, 0.0))
    assert f.random == pytest.approx((4 / 9 + 1 / 9 + 0) / 3)
    assert f.random_worst == 0.0


def test_random_attacker_window_as_long_as_the_horizon_and_longer():
    # d = T: the one window (0, T] is caught iff the node had any visit
    f = one([[3, 4], []], 10, 10)
    assert f.per_node_random == (1.0, 0.0)
    # d > T: no window fits in the horizon, both random figures are undefined
    f = one([[3, 4], []], 10, 11)
    assert f.random is None and f.random_worst is None and f.per_node_random is None


def test_random_attacker_visit_at_t_equals_one_and_at_T():
    # visits at 1 and at T = 6, d = 1: windows (s, s+1], s = 0..5, caught at s = 0 and s = 5
    assert one([[1, 5]], 6, 1).random == pytest.approx(2 / 6)


# -- timing attacker, by hand --------------------------------------------------------------------
def test_timing_attacker_hand_worked():
    # T = 60, ⌊T/2⌋ = 30. Node 0: five intervals of 6 end at 6 … 30 (the last one exactly at
    # ⌊T/2⌋: a learning interval); then 2, 4, 8, 3 start at 30, 32, 36, 44 (the first one exactly
    # at ⌊T/2⌋: a scoring interval). d = 3: k = 0, 1, 2 succeed on all 5 (6 > k + 3), k = 3 on
    # none; equal fraction and opportunities: smallest k = 0. Scoring at k = 0: opportunities 4,
    # successes (Δ > 3) 4 and 8: capture 1 − 2/4.
    f = one([[6] * 5 + [2, 4, 8, 3]], 60, 3)
    assert plan_tuple(f.plan) == (0, 0, 5, 5, 2, 4)
    assert f.timing == pytest.approx(0.5)


def test_an_interval_across_the_half_is_in_neither_half():
    # T = 40, half 20: 4,4,4,4,3 end at 19; the interval 19 → 21 is neither learning nor scoring;
    # 5, 5, 5 start at 21 …: scoring. d = 1: best k = 0..2 (frac 1: 3 > k + 1 fails at k = 2 for
    # the 3 only) -> k = 0 with 5 opportunities, 5 successes.
    f = one([[4, 4, 4, 4, 3, 2, 5, 5, 5]], 40, 1)
    assert plan_tuple(f.plan) == (0, 0, 5, 5, 3, 3)
    assert f.timing == 0.0
    # The same without the fifth learning interval (4 only) has no plan: the straddling one
    # does not count as a learning interval.
    f = one([[4, 4, 4, 4, 5, 5, 5, 5]], 40, 1)  # ends at 16, then 16 → 21 straddles
    assert f.plan is None and f.timing is None


def test_an_interval_ending_exactly_at_the_half_is_learning_and_one_starting_there_scores():
    # T = 20, half 10: five intervals of 2 end at 10; with one less (ending at 8) there would be
    # only 4. The interval 10 → 15 starts exactly at the half: the only scoring opportunity.
    f = one([[2] * 5 + [5]], 20, 1)
    assert f.plan.learning_opportunities == 5
    assert f.plan.scoring_opportunities == 1 and f.plan.scoring_successes == 1
    assert f.timing == 0.0
    # odd T: ⌊21/2⌋ = 10, the same split
    assert plan_tuple(one([[2] * 5 + [5]], 21, 1).plan) == plan_tuple(f.plan)


def test_tie_highest_success_fraction_wins():
    # d = 3, T = 200 (every interval is a learning one). Node 0 = 2,2,8,8,8: 3/5 at k = 0 and
    # k = 1. Node 1 = 1,9,9,9,9,9: k = 0: 5/6 with 6 opportunities; k = 1: 5/5 = 1. The highest
    # fraction wins over more opportunities: node 1, k = 1.
    f = one([[2, 2, 8, 8, 8], [1, 9, 9, 9, 9, 9]], 200, 3)
    assert plan_tuple(f.plan)[:4] == (1, 1, 5, 5)


def test_tie_more_opportunities_beats_smaller_k_and_smaller_v():
    # d = 3. Node 0 = 6,6,6,6,6: fraction 1 at k = 0 with 5 opportunities. Node 1 =
    # 1,9,9,9,9,9,9: k = 0: 6/7; k = 1: 6/6 = 1 with 6 opportunities -> node 1, k = 1.
    f = one([[6] * 5, [1] + [9] * 6], 200, 3)
    assert plan_tuple(f.plan)[:4] == (1, 1, 6, 6)


def test_tie_smaller_k_beats_smaller_v():
    # d = 3. Node 0 = 2,2,8,8,8,8,8: fraction 1 first at k = 2 (5 opportunities). Node 1 =
    # 8,8,8,8,8: fraction 1 at k = 0 with 5 opportunities -> node 1, k = 0.
    f = one([[2, 2] + [8] * 5, [8] * 5], 200, 3)
    assert plan_tuple(f.plan)[:4] == (1, 0, 5, 5)


def test_tie_smaller_v_last():
    # nodes 1 and 2 are the same (fraction 1, 5 opportunities at k = 0); node 0 is worse
    f = one([[1] * 6, [8] * 5, [8] * 5], 200, 3)
    assert plan_tuple(f.plan)[:2] == (1, 0)


def test_null_with_fewer_than_five_learning_opportunities():
    assert MIN_LEARNING_OPPORTUNITIES == 5
    # four learning intervals at every node, many scoring ones (T = 40, half 20)
    # node 0's intervals end at 5, 10, 15, 20, then 2s from 20 on; node 1's at 4 … 16, then
    # 16 → 21 lies across the half, then 2s from 21 on
    f = one([[5] * 4 + [2] * 10, [4, 4, 4, 4, 5] + [2] * 9], 40, 2)
    assert f.plan is None and f.timing is None
    assert f.random is not None  # the random attacker is still defined
    # no visit at all
    f = one([[], []], 40, 2)
    assert f.plan is None and f.timing is None and f.random == 0.0


def test_null_when_the_chosen_plan_has_no_scoring_opportunity():
    # T = 102, half 51. Node 0 learns 1, 10×5 (ends at 51); d = 2: k = 0: 5/6, k = 1: 5/5 -> k = 1.
    # Its scoring intervals are twenty 1s: none longer than k = 1, so no scoring opportunity.
    # Node 1 (10×4 then 1s: fifteen learning intervals) qualifies only at k = 0, with 4/15.
    f = one([[1] + [10] * 5 + [1] * 20, [10] * 4 + [1] * 20], 102, 2)
    assert plan_tuple(f.plan) == (0, 1, 5, 5, 0, 0)
    assert f.timing is None
    # and with no closed interval at all in the second half
    f = one([[4] * 5], 40, 1)
    assert plan_tuple(f.plan) == (0, 0, 5, 5, 0, 0) and f.timing is None


def test_the_attacker_waits_out_the_short_intervals():
    # d = 10. Node 0 = 6×10, 40×5: k = 0: 5/15; k = 6 … 29: only the 40s are opportunities and
    # all succeed (40 > k + 10): the smallest such k, 6.
    f = one([[6] * 10 + [40] * 5], 1000, 10)
    assert plan_tuple(f.plan)[:4] == (0, 6, 5, 5)


def test_no_success_anywhere_ties_on_opportunities():
    # node 0 = 20×5, 1: with d = 30 nothing succeeds, every plan with 5 opportunities has
    # fraction 0 and the tie goes to more opportunities: k = 0 (6 of them).
    f = one([[20] * 5 + [1]], 400, 30)
    assert plan_tuple(f.plan)[:4] == (0, 0, 0, 6)


def test_record_has_the_three_keys_per_duration():
    rec = attacks_record([[6] * 5 + [2, 4, 8, 3]], 60, [3, 20])
    assert list(rec) == ["3", "20"]
    assert set(rec["3"]) == {"random", "random_worst", "timing"}
    assert rec["3"]["timing"] == pytest.approx(0.5)


@pytest.mark.parametrize("bad", [[0], [-1], [2.5], [True], [], [3, 3], ["4"], [2**63]])
def test_bad_durations_are_refused(bad):
    with pytest.raises(ValueError):
        check_durations(bad)


@pytest.mark.parametrize("bad", [5, "20", b"20"])
def test_durations_that_are_no_list_are_refused_by_name(bad):
    # a bare number is no list, and a string's characters must not pass for durations
    with pytest.raises(ValueError, match=re.escape(f"attack durations must be a list of "
                                                   f"integers >= 1 (got {bad!r})")):
        attack_figures([[2, 3]], 10, bad)


def test_durations_are_sorted():
    assert check_durations([45, 20]) == [20, 45]


@pytest.mark.parametrize("bad_intervals,steps", [([[3, 0]], 10), ([[6, 6]], 10), ([[2]], 0),
                                                 ([[6.5]], 60), ([[True]], 10)])
def test_bad_intervals_are_refused(bad_intervals, steps):
    with pytest.raises(ValueError):
        attack_figures(bad_intervals, steps, [2])


@pytest.mark.parametrize("bad_intervals,message", [
    # 2^63 as uint64 would wrap to a negative int64 and fail on an index
    ([[np.uint64(2**63)]], "node 0 has an interval of 9223372036854775808, past the horizon 10"),
    ([[np.uint64(3)], [np.uint64(2**64 - 1)]], "node 1 has an interval of 18446744073709551615"),
    ([[[1, 2]]], "intervals must be one list of positive integers per patrol node"),
    ([[1, [2]]], "intervals must be one list of positive integers per patrol node"),
    ([5], "intervals must be one list of positive integers per patrol node"),
])
def test_malformed_intervals_are_refused_by_name(bad_intervals, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        attack_figures(bad_intervals, 10, [1])


@pytest.mark.parametrize("far", [10**6, 2**60, 2**62, 2**63 - 1])
def test_every_duration_past_the_horizon_is_the_one_just_past_it(far):
    # d > T: no window fits (random is null), and a plan with a scoring opportunity catches
    # always; 2^60 and up once overflowed the plan search's int64 keys
    intervals = [[6, 6, 6, 6, 6, 2, 4, 8, 3], [10, 10, 10, 10, 10, 10]]
    just_past, past = one(intervals, 60, 61), one(intervals, 60, far)
    assert past.random is None and past.timing == just_past.timing == 1.0
    assert past.plan == just_past.plan is not None


def test_default_rule():
    # R/2 and R, rounded half up, at least 1, distinct
    assert default_durations(78.0) == [39, 78]
    assert default_durations(77.0) == [39, 77]   # 38.5 rounds up
    assert default_durations(1.0) == [1]         # 0.5 -> 1 and 1 -> 1
    assert default_durations(2.4) == [1, 2]


# -- fast == brute force ------------------------------------------------------------------------
@st.composite
def runs(draw):
    T = draw(st.integers(1, 120))
    nodes = draw(st.integers(1, 4))
    node_intervals = []
    for _ in range(nodes):
        if draw(st.booleans()):  # dense: short intervals, so the timing attacker has plans
            ivs, total = [], 0
            for x in draw(st.lists(st.integers(1, 12), max_size=60)):
                if total + x > T:
                    break
                ivs.append(x)
                total += x
        else:  # any set of visit times in 1..T
            times = sorted(draw(st.sets(st.integers(1, T), max_size=T)))
            ivs = [b - a for a, b in zip([0] + times, times)]
        node_intervals.append(ivs)
    d = draw(st.integers(1, T + 3))
    return node_intervals, T, d


@settings(max_examples=400, deadline=None)
@given(runs())
def test_fast_equals_brute_force(case):
    node_intervals, T, d = case
    f = one(node_intervals, T, d)
    ref = brute_random(node_intervals, T, d)
    if ref is None:
        assert f.random is None and f.random_worst is None
    else:
        assert f.per_node_random == tuple(float(p) for p in ref)  # caught / windows, exactly
        assert f.random == pytest.approx(float(sum(ref) / len(ref)), abs=1e-12)
        assert f.random_worst == pytest.approx(float(min(ref)), abs=1e-12)
    timing, plan = brute_timing(node_intervals, T, d)
    assert (None if f.plan is None else plan_tuple(f.plan)) == plan
    assert (f.timing is None) == (timing is None)
    if timing is not None:
        assert f.timing == float(timing)


@settings(max_examples=60, deadline=None)
@given(runs(), st.lists(st.integers(1, 130), min_size=1, max_size=4, unique=True))
def test_several_durations_are_each_the_single_one(case, durations):
    node_intervals, T, _ = case
    both = attack_figures(node_intervals, T, durations)
    assert list(both) == sorted(durations)
    for d in durations:
        assert both[d] == one(node_intervals, T, d)


# -- patrol eval ----------------------------------------------------------------------------------
def _records(out):
    return [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]


@pytest.fixture(scope="module")
def attack_eval(tmp_path_factory):
    out = tmp_path_factory.mktemp("attacks") / "res"
    r = run_patrol("eval", "--map", "grid", "--robots", "3", "--policy", "greedy", "--policy",
                   "random", "--runs", "3", "--steps", "600", "--seed", "2",
                   "--attack-durations", "45,20", "--out", out, "--no-progress")
    assert r.returncode == 0, r.stderr
    return r, out


def test_eval_records_carry_both_attackers_per_duration(attack_eval):
    _, out = attack_eval
    records = _records(out)
    assert len(records) == 6
    for rec in records:
        assert list(rec["attacks"]) == ["20", "45"]
        for d in (20, 45):
            got = rec["attacks"][str(d)]
            assert set(got) == {"random", "random_worst", "timing"}
            ref = brute_random(rec["intervals"], rec["steps"], d)
            assert got["random"] == pytest.approx(float(sum(ref) / len(ref)), abs=1e-12)
            assert got["random_worst"] == float(min(ref))
            timing, _ = brute_timing(rec["intervals"], rec["steps"], d)
            assert got["timing"] == (None if timing is None else float(timing))


def test_eval_summary_means_leave_nulls_out_and_count_them(attack_eval):
    _, out = attack_eval
    summary = json.loads((out / "summary.json").read_text())
    records = _records(out)
    assert summary["inputs"]["attack_durations"] == [20, 45]
    seen_null = False
    for label, recs in (("greedy", records[:3]), ("random", records[3:])):
        entry = summary["policies"][label]["attacks"]
        for d in ("20", "45"):
            for key in ("random", "random_worst", "timing"):
                values = [r["attacks"][d][key] for r in recs]
                defined = [v for v in values if v is not None]
                assert entry[d][f"{key}_null_runs"] == len(values) - len(defined)
                seen_null |= len(defined) < len(values)
                if defined:
                    assert entry[d][key]["mean"] == pytest.approx(statistics.fmean(defined))
                else:
                    assert entry[d][key] is None
    # T = 600 leaves greedy about three learning intervals of ~80 steps at a node: at least one
    # run somewhere has no timing plan, so the null count is exercised
    assert seen_null


def test_eval_prints_the_attack_table(attack_eval):
    r, _ = attack_eval
    lines = r.stdout.splitlines()
    header = [line for line in lines if line.startswith("policy")][1]
    for d in (20, 45):
        assert f"random d={d}" in header and f"timing d={d}" in header
    row = [line for line in lines if line.startswith("random ")][1]
    assert len(re.findall(r"[0-9.]+ ± [0-9.]+|null \(\d+ runs\)", row)) == 6


def test_eval_default_durations_are_half_and_whole_ideal_revisit_interval(patrol, tmp_path):
    # grid's shortest closed walk through all 25 patrol nodes is 234 steps (tour.py): with 3
    # robots R = 78, so the default durations are 39 and 78
    r = patrol("eval", "--map", "grid", "--robots", "3", "--runs", "1", "--steps", "200",
               "--out", tmp_path / "o", "--no-progress")
    assert r.returncode == 0, r.stderr
    (rec,) = _records(tmp_path / "o")
    assert list(rec["attacks"]) == ["39", "78"]


@pytest.mark.parametrize("value", ["0", "-5", "20,20", "x", "", "2.5",
                                   # the first three read as 20 or 20,45 when blanks are skipped;
                                   # int() takes the others
                                   "20,,45", ",20", "20,", "+7", "007", "\u0663", "20, 45"])
def test_eval_bad_attack_durations_exit_2(patrol, tmp_path, value):
    out = tmp_path / "out"
    r = patrol("eval", "--map", "grid", "--robots", "3", "--runs", "1", "--steps", "20",
               "--attack-durations", value, "--out", out, "--no-progress")
    assert r.returncode == 2, (r.stdout, r.stderr)
    (line,) = r.stderr.strip().splitlines()
    assert "--attack-durations" in line and "Traceback" not in r.stderr
    assert not out.exists()
