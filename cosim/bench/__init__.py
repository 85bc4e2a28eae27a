"""Benchmarks: the monolithic reference, the master against a hand-written loop, and the exported system in other SSP tools."""
