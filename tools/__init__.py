"""Repository tooling: the generated documentation pages (``python -m tools.gendocs``)."""
