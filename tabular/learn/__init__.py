"""The paper's algorithm run with tables on a tabular CMDP (docs/math.md §8): vector
Q-learning for the low level, a logits-table meta-policy, PID on λ, and the comparison
of the learned answer with the exact one."""
