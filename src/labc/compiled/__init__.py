"""Compiled (Numba) pieces of the simulation engine.

Nothing is imported here: each submodule compiles (or loads from Numba's cache) its
functions when it is first imported, so ``import labc.compiled`` stays cheap.

Submodules
----------
dop853
    SciPy's DOP853 Runge-Kutta integrator ported to Numba, step for step.
"""
