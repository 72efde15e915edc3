"""Benchmarks (not timed tests): each writes its numbers, command and machine to docs/results/."""
