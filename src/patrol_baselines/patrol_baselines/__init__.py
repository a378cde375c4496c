"""Classic patrol strategies as `patrol.policies` plugins: random, greedy, cbls, cyclic, softmax."""
