"""Benchmarks (speed targets live here, never in the tests). Run e.g. ``python -m bench.bench_eom``."""
