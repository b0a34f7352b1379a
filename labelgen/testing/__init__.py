"""Synthetic data with analytic answers for the tests and benchmarks; no `labelgen` command uses it.

- eval_scenes: posed views of a folded textured plane (MegaDepth-1500's layout) and HPatches-layout sequences.
- train_batches: pair batches in the PairDataset contract, made in memory.
"""
