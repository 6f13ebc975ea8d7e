"""The `aecom` package: end-to-end tooling (the main job, recordings, the conformance checker)."""
