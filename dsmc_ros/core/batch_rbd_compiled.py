"""Compiled batch rigid-body kernels (numba): not written yet, so the NumPy reference runs."""
AVAILABLE = False
"""True once the compiled kernels can run."""
