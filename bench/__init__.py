"""Benchmarks: `make bench` runs them; see docs/performance.md."""
