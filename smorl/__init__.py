"""smorl — feasible scalarizations in constrained multi-objective RL.

The shared core: pure NumPy (no torch, no MuJoCo). Sign conventions, z grids,
Pareto fronts and hypervolume, the PID Lagrangian, Boltzmann/entropy helpers,
SMDP return accumulation, typed configs (:mod:`smorl.config`), the dense reference
computations the tests check against (:mod:`smorl.reference`), safe file output, and
the ``smorl`` command.
"""

__version__ = "0.1.0"
