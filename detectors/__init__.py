"""The detector side: algorithms, the worker runtime, its sources, recordings, simulation,
evaluation and calibration (one subpackage per job; see docs/architecture.md)."""
