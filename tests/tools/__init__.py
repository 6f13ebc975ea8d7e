"""Tests of the lint rules in tools/."""
