"""Lint rules of the project that no off-the-shelf tool checks (run by `make lint`)."""
