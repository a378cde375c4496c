"""Classic patrol strategies as `patrol.policies` plugins: random, greedy, cbls, cyclic (alias cgg),
softmax, and the field's strategies of patrolling_sim: cr, hcr, hpcc, msp, gbs, sebs, dtag; markov."""
