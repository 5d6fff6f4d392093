"""Benchmarks: `python -m benchmarks [--quick] [--json OUT]` prints one table of every figure."""
