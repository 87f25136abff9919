"""Performance benchmarks (not tests): `make bench` runs every benchmarks/bench_*.py."""
