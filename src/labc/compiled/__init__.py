"""The compiled engine: the same laws, plants and references, run by Numba kernels.

Nothing heavy is imported here; the kernels compile (or load from the disk cache) on first use.
"""
