"""Scripts that regenerate the tables of docs/experiments.md (run from the repository root)."""
