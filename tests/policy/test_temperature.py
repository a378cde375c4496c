"""A model's calibrated default temperature, and the adaptive entropy bonus."""

import math

import numpy as np
import pytest

from patrol_sim.evaluation import resolve_policies
from patrol_sim.policy import PolicyError

from patrol_policy.checkpoint import load_model
from patrol_policy.ppo import PPOConfig, adapt_ent_coef

from policy_support import model_file, patrol_here, plugin_probs as _probs



def test_model_temperature_is_the_default_and_an_explicit_one_wins(tmp_path, grid):
    hot = model_file(tmp_path, "hot.pt", temperature=3.0)
    plain = model_file(tmp_path, "plain.pt")  # same weights, no calibrated temperature
    pol, p_default = _probs(grid, hot)
    assert pol.temperature == 3.0
    _, p_plain_t3 = _probs(grid, plain, temperature=3.0)
    np.testing.assert_allclose(p_default, p_plain_t3, rtol=1e-12)
    pol, p_plain = _probs(grid, plain)
    assert pol.temperature == 1.0
    assert np.abs(p_plain - p_default).max() > 1e-3  # the temperature did change something
    pol, p_explicit = _probs(grid, hot, temperature=1.0)  # explicit beats the model's
    assert pol.temperature == 1.0
    np.testing.assert_allclose(p_explicit, p_plain, rtol=1e-12)
    # higher temperature, flatter distribution: entropy rises
    ent = lambda p: -sum(x * math.log(x) for x in p if x > 0)
    assert ent(p_default) > ent(p_plain)


def test_bad_model_temperature_is_a_one_line_policy_error(tmp_path, grid):
    bad = model_file(tmp_path, "bad.pt", temperature=-1.0)
    with pytest.raises(PolicyError, match="temperature"):
        _probs(grid, bad)
    with pytest.raises(PolicyError, match="temperature"):
        resolve_policies(["gat_mat:temperature=-2"])


def test_dense_team_temperature_applies_below_its_revisit_bound(tmp_path, grid):
    """grid with 3 robots: lap 234 steps, R = 78. A pair applies only where R is below its
    bound, the smallest applying bound wins, and an explicit temperature beats it."""
    from patrol_sim.tour import ideal_revisit_interval

    assert ideal_revisit_interval(grid, 3) == 78
    dense = model_file(tmp_path, "dense.pt", temperature=0.5, temperature_below=[[50, 2], [80, 4]])
    pol, p_dense = _probs(grid, dense)
    assert pol.temperature == 4.0
    assert "ideal revisit interval 78.0 steps, below 80" in pol.note and "\n" not in pol.note
    _, p_t4 = _probs(grid, dense, temperature=4.0)
    np.testing.assert_allclose(p_dense, p_t4, rtol=1e-12)
    both = model_file(tmp_path, "both.pt", temperature=0.5, temperature_below=[[80, 4], [100, 8]])
    pol, _ = _probs(grid, both)  # 78 is below both bounds: the smaller one, 80, wins
    assert pol.temperature == 4.0 and "below 80" in pol.note
    pol, _ = _probs(grid, dense, temperature=0.5)  # explicit: no dense-team temperature
    assert pol.temperature == 0.5 and pol.note == ""
    at_bound = model_file(tmp_path, "at.pt", temperature=0.5, temperature_below=[[78, 4]])
    pol, p_at = _probs(grid, at_bound)  # R = 78 is not below 78: the model's one temperature
    assert pol.temperature == 0.5 and pol.note == ""
    _, p_half = _probs(grid, at_bound, temperature=0.5)
    np.testing.assert_allclose(p_at, p_half, rtol=1e-12)
    assert np.abs(p_dense - p_half).max() > 1e-3


@pytest.mark.parametrize("pairs", [[[80, -1]], [[80]], "x", [[80, 2], [50, 4]], [[0, 2]]])
def test_bad_dense_team_temperatures_are_a_one_line_policy_error(tmp_path, grid, pairs):
    bad = model_file(tmp_path, "bad.pt", temperature_below=pairs)
    with pytest.raises(PolicyError, match="temperature_below") as err:
        _probs(grid, bad)
    assert "\n" not in str(err.value)


def test_train_stores_dense_team_temperatures_and_a_resume_keeps_them(tmp_path):
    out = tmp_path / "d.pt"
    args = ["train", "--map", "grid", "--robots", "3", "--episodes", "2", "--envs", "2",
            "--steps", "40", "--seed", "5", "--no-progress"]
    proc = patrol_here(*args, "--out", str(out), "--default-temperature-below", "80:4",
                       "--default-temperature-below", "50:2")
    assert proc.returncode == 0, proc.stderr
    _, meta = load_model(out)
    assert meta["temperature_below"] == [[50.0, 2.0], [80.0, 4.0]]  # sorted by R
    proc = patrol_here(*args, "--resume", str(out), "--out", str(out), "--default-temperature", "0.7")
    assert proc.returncode == 0, proc.stderr
    _, meta = load_model(out)
    assert meta["temperature_below"] == [[50.0, 2.0], [80.0, 4.0]] and meta["temperature"] == 0.7
    for bad, says in ((["40"], "expected R:T"), (["40:0"], "positive"),
                      (["40:2", "40:4"], "one R twice")):
        flags = [a for value in bad for a in ("--default-temperature-below", value)]
        proc = patrol_here(*args, "--out", str(tmp_path / "bad.pt"), *flags)
        assert proc.returncode == 2 and says in proc.stderr, (bad, proc.stderr)
        assert "Traceback" not in proc.stderr and not (tmp_path / "bad.pt").exists()


def test_entropy_coefficient_follows_the_target():
    cfg = PPOConfig(target_entropy=0.5, ent_lr=2.0, ent_coef=0.05)
    up = adapt_ent_coef(0.05, 0.3, cfg)  # too deterministic: stronger bonus
    down = adapt_ent_coef(0.05, 0.8, cfg)  # too random: weaker bonus
    assert up == pytest.approx(0.05 * math.exp(0.4)) and down == pytest.approx(0.05 * math.exp(-0.6))
    assert adapt_ent_coef(0.05, 0.5, cfg) == pytest.approx(0.05)
    assert adapt_ent_coef(0.4, 0.0, cfg) == cfg.ent_coef_max
    assert adapt_ent_coef(0.006, 1.1, cfg) == cfg.ent_coef_min
    with pytest.raises(ValueError):
        PPOConfig(target_entropy=0.5, ent_coef=0.0).check()


def test_train_stores_the_default_temperature_and_adapts_the_bonus(tmp_path):
    out = tmp_path / "t.pt"
    args = ["train", "--map", "grid", "--robots", "3", "--episodes", "4", "--envs", "2",
            "--steps", "60", "--seed", "5", "--target-entropy", "0.3", "--ent-coef", "0.05",
            "--out", str(out), "--no-progress"]
    proc = patrol_here(*args)
    assert proc.returncode == 0, proc.stderr
    _, meta = load_model(out)
    assert "temperature" not in meta
    import csv
    rows = list(csv.DictReader(open(out.with_suffix(".csv"))))
    # untrained policies are far more random than 0.3 nats: the bonus shrinks after update 1
    assert float(rows[0]["ent_coef"]) == pytest.approx(0.05)
    assert float(rows[1]["ent_coef"]) < 0.05
    # calibrate afterwards: resume with no episodes left, store the temperature
    proc = patrol_here(*args[:-3], "--resume", str(out), "--out", str(out),
                       "--default-temperature", "1.5", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    _, meta2 = load_model(out)
    assert meta2["temperature"] == 1.5 and meta2["episodes"] == 4
    assert meta2["command"].startswith(meta["command"])
    spec = resolve_policies([f"gat_mat:model={out}"])[0]
    from patrol_sim.maps import load_map
    assert spec.build(load_map("grid"), 3, 0)[0].temperature == 1.5


def test_interval_surprise_bonus_only_adds_reward_and_rewards_rare_intervals(grid):
    from patrol_policy.features import map_context
    from patrol_policy.vec_env import VecPatrolEnv

    def first_slot(inp):  # a fixed policy: both runs make the same decisions
        n = inp.own.shape[0]
        return np.zeros(n, dtype=np.int64), np.zeros(n, np.float32), np.zeros(n, np.float32)

    scale = 0.01 / map_context(grid, 3).time_scale
    plain = VecPatrolEnv(grid, 3, 300, "extended", 0.99, scale).run([11, 12], first_slot)
    bonus = VecPatrolEnv(grid, 3, 300, "extended", 0.99, scale, hg_bonus=0.5).run([11, 12],
                                                                                first_slot)
    np.testing.assert_array_equal(plain.action, bonus.action)
    np.testing.assert_array_equal(plain.seg_steps, bonus.seg_steps)
    extra = bonus.seg_return - plain.seg_return
    assert (extra >= -1e-12).all() and extra.max() > 0
    # each bonus is at most hg_bonus (1 - γ) ln(10 + visits), at least hg_bonus (1 - γ) ln(1 + 1/...)
    assert extra.max() <= 0.5 * 0.01 * np.log(10 + 300) + 1e-12


def test_hg_weight_reward_adds_up_to_the_episodes_h_g():
    """With γ = 1 the H_G reward of an episode is λ · reward_scale · steps · H_G(T): the changes
    of every H(v) add up (no robot of these seeds arrives at T itself, whose visits end no
    segment). Visits into a common bin lower H(v), so some rewards are negative."""
    from patrol_sim.maps import load_map
    from patrol_policy.vec_env import VecPatrolEnv

    irregular = load_map("irregular")

    def first_slot(inp):
        n = inp.own.shape[0]
        return np.zeros(n, dtype=np.int64), np.zeros(n, np.float32), np.zeros(n, np.float32)

    def run(weight):
        env = VecPatrolEnv(irregular, 4, 600, "extended", 1.0, 0.5, hg_weight=weight)
        return env.run([5, 6], first_slot)

    plain, one, two = run(0.0), run(1.0), run(2.0)
    np.testing.assert_array_equal(plain.action, one.action)
    extra = one.seg_return - plain.seg_return
    h_g = sum(m.entropy for m in one.episodes)
    assert h_g > 1.0
    assert extra.sum() == pytest.approx(0.5 * 600 * h_g, rel=1e-9)
    assert extra.min() < 0 < extra.max()
    np.testing.assert_allclose(two.seg_return - plain.seg_return, 2 * extra, rtol=1e-9, atol=1e-9)


def test_steady_hg_credit_weighs_each_increment_by_the_time_of_its_visit():
    """γ = 1: a robot's segment ends with its arrival, the one visit it earns H_G reward for, so
    the steady reward of a segment is the telescoped one times t_arrival / T, t_arrival its
    decision time plus its steps (walked along each robot's chain of decisions)."""
    from patrol_sim.maps import load_map
    from patrol_policy.vec_env import VecPatrolEnv

    irregular = load_map("irregular")

    def first_slot(inp):
        n = inp.own.shape[0]
        return np.zeros(n, dtype=np.int64), np.zeros(n, np.float32), np.zeros(n, np.float32)

    def run(weight, credit):
        env = VecPatrolEnv(irregular, 4, 600, "extended", 1.0, 0.5, hg_weight=weight,
                           hg_credit=credit)
        return env.run([5, 6], first_slot)

    plain, tele, steady = run(0.0, "steady"), run(1.0, "telescoped"), run(1.0, "steady")
    np.testing.assert_array_equal(plain.action, steady.action)
    t_decision = np.full(len(plain), -1)
    for i in range(len(plain)):  # the first decision of each robot is at t = 0
        if t_decision[i] < 0:
            t_decision[i] = 0
        if plain.nxt[i] >= 0:
            t_decision[plain.nxt[i]] = t_decision[i] + plain.seg_steps[i]
    valid = plain.nxt >= 0
    t_arrival = (t_decision + plain.seg_steps)[valid]
    extra_tele = (tele.seg_return - plain.seg_return)[valid]
    extra_steady = (steady.seg_return - plain.seg_return)[valid]
    assert np.abs(extra_tele).max() > 0 and t_arrival.min() < 100 < t_arrival.max()
    np.testing.assert_allclose(extra_steady, extra_tele * t_arrival / 600, rtol=1e-9, atol=1e-12)
