import os

# analysis/ refuses float32; turn float64 on before anything imports JAX.
os.environ.setdefault("JAX_ENABLE_X64", "1")
os.environ.setdefault("MPLBACKEND", "Agg")
# The suite compiles through JAX's persistent cache, as before the stored executables
# (analysis._executables), which tests/test_executables.py and the tests that name them
# switch on: built cold, they would make a first run of the suite twice as long.
os.environ.setdefault("GRANULAR_JAX_EXECUTABLES", "0")

import granular

# the process settings of a run (one malloc arena, the persistent cache with XLA's log quiet), made
# before any test module loads JAX, as the command line makes them
granular.configure()
