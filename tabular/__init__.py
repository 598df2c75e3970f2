"""Tabular CMDP sandbox: model and .npz I/O, gridworlds, planning, the occupancy LP,
exact fronts, the exact meta-policy, the learned tabular algorithm, plots."""

from tabular.model import TabularCMDP, load_cmdp

__all__ = ["TabularCMDP", "load_cmdp"]
