"""Benchmarks for iknap-env."""
