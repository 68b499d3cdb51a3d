"""Benchmarks: each figure against a baseline run in the same process, reported as a ratio.

The core's benchmarks live here, one module each, with the one timing helper they share
(`ksyn_runtime.bench.timing`); the CLI commands only parse flags and print:

- `kmp`: KMP query and adaptation speed against a naive implementation (`ksyn bench kmp`);
- `tree`: a task tree's tick cost against a bare py_trees tree of its shape (`ksyn bench tree`);
- `bus`: codec and query round-trip costs against in-process copies and queues (`ksyn bench bus`);
- `pcd`: PCD reading with liblzf against the pure-Python LZF decoder (`ksyn bench pcd`).

Benchmarks that need a plugin live in that plugin and use the same timing helper:
`ksyn bench perception` (the sim plugin renders its frame), `ksyn bench synergies` (the baselines
plugin owns the paper's comparison), `ksyn bench hand` (the INSPIRE plugin).
"""
