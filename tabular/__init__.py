"""The tabular sandbox (docs/tabular.md, docs/architecture.md).

:mod:`tabular.model` (the CMDP and its ``.npz`` file), :mod:`tabular.gridworld` (the
corridor and Garnet instances), :mod:`tabular.exact` (planning, the occupancy LP, the
Lagrangian oracles, option models, fronts, the exact meta-policy, the fixed-vs-switching
comparisons), :mod:`tabular.learn` (the paper's algorithm with tables),
:mod:`tabular.plots` and :mod:`tabular.cli` (the ``smorl tabular`` commands).
"""

from tabular.model import TabularCMDP, load_cmdp

__all__ = ["TabularCMDP", "load_cmdp"]
