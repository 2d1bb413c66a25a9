"""Benchmarks behind `softarm bench`: each prints numbers and asserts nothing; none is a test."""
