"""Exact solvers on a known tabular CMDP: planning, the occupancy LP, the Lagrangian
policy-iteration oracles, the canonical options and the option SMDP, fronts, the exact
meta-policy, and the fixed-vs-switching comparisons (docs/math.md §2–§6, §9)."""
