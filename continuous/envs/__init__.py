"""The corridor environment (``point_obstacle``), its wrappers and the render command.

Kept import-light: importing this package does not import MuJoCo.
"""
