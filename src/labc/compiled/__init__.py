"""The compiled engine: the same laws, plants and references, run by Numba kernels.

Nothing heavy is imported here; the kernels compile (or load from the disk cache) on first use.

* :mod:`labc.compiled.dop853`: SciPy's DOP853, ported to Numba step for step;
* :mod:`labc.compiled.programs` and :mod:`labc.compiled.kernels`: references as programs for
  one interpreter kernel, and the LABC law (the python engines' own function, compiled);
* :mod:`labc.compiled.loops`: the closed loops as right-hand sides and step checks;
* :mod:`labc.compiled.engine`: the continuous engine that drives them.
"""
