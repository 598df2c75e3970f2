"""Figures of the tabular sandbox (fronts, gridworld maps, the exact and the learned
meta-policy). Every function writes a PNG atomically and closes its figure."""
