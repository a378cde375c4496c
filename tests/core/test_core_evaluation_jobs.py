"""`evaluate(..., jobs=J)`: the runs of a batch spread over worker processes give the batch of
one process, record for record; a failing run stops the batch with its own error."""

import os
import signal

import pytest

from patrol_sim.evaluation import EvaluationError, PolicySpec, evaluate, resolve_policies, resolve_team
from patrol_sim.maps import load_map
from patrol_sim.policy import Policy, PolicyError


def _run_seed(rng) -> int:
    return rng.bit_generator.seed_seq.entropy[0]  # robot_stream(seed, r) seeds with [seed, 3, r]


class FailsOnSeedSeven(Policy):
    """Defined at module level so that a spawned worker can import it by name."""

    name = "fails_on_seed_seven"

    def decide(self, obs, buffer):
        if _run_seed(self.rng) == 7 and obs.t > 20:
            raise PolicyError("fails_on_seed_seven: seed 7 reached t = 21")
        return self.map.neighbours[obs.robot_node[self.robot_id]][0]


class KilledOnSeedSix(Policy):
    """Its worker process is killed mid-run (as by the kernel when out of memory)."""

    name = "killed_on_seed_six"

    def decide(self, obs, buffer):
        if _run_seed(self.rng) == 6 and obs.t > 20:
            os.kill(os.getpid(), signal.SIGKILL)
        return self.map.neighbours[obs.robot_node[self.robot_id]][0]


def _records(results):
    return {label: [r.record() for r in batch] for label, batch in results.items()}


def test_worker_processes_give_the_serial_batch():
    grid = load_map("grid")
    specs = resolve_policies(["greedy", "cbls", "random"]) + [resolve_team("greedy;cbls;random", 3)]
    serial = evaluate(grid, 3, specs, runs=3, steps=300, seed=40, trace=True)
    seen = []
    parallel = evaluate(grid, 3, specs, runs=3, steps=300, seed=40, trace=True, jobs=2,
                        progress=lambda label, run: seen.append((label, run.seed)))
    assert list(parallel) == list(serial)  # the policies' order
    assert _records(parallel) == _records(serial)
    assert sorted(seen) == sorted((s.label, 40 + k) for s in specs for k in range(3))
    # more workers than runs, and one run only
    assert _records(evaluate(grid, 3, specs[:1], runs=1, steps=200, seed=3, jobs=4)) == \
        _records(evaluate(grid, 3, specs[:1], runs=1, steps=200, seed=3))


def test_a_run_that_fails_in_a_worker_raises_its_error():
    spec = PolicySpec("fails_on_seed_seven", {}, "fails_on_seed_seven", FailsOnSeedSeven)
    grid = load_map("grid")
    with pytest.raises(PolicyError, match="seed 7 reached t = 21"):
        evaluate(grid, 3, [spec], runs=4, steps=100, seed=5, jobs=2, attacks=False)


def test_a_worker_that_dies_is_an_error_not_a_hang():
    spec = PolicySpec("killed_on_seed_six", {}, "killed_on_seed_six", KilledOnSeedSix)
    with pytest.raises(EvaluationError, match="ended abruptly"):
        evaluate(load_map("grid"), 3, [spec], runs=4, steps=100, seed=5, jobs=2, attacks=False)


@pytest.mark.parametrize("jobs", [0, -1, 1.5, "2"])
def test_jobs_must_be_a_positive_integer(jobs):
    with pytest.raises(ValueError, match="jobs must be a positive integer"):
        evaluate(load_map("grid"), 3, resolve_policies(["greedy"]), runs=1, steps=10, jobs=jobs)
