"""Benchmarks that score generated motion against what was really played."""
