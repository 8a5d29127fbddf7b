"""Benchmarks. Each module has `run(quick: bool) -> list[Figure]`; `python -m bench` runs them all."""
