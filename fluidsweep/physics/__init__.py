"""Pure force laws: numba-compiled functions of scalars, callable from Python for tests and plots."""
