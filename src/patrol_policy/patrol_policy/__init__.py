"""patrol_policy: the learned strategy (GAT encoder + MAT decoder, PPO) and the policy-side nodes."""
