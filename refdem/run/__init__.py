"""Running the model: the one step loop with its observers, packing, simulate,
results and their files, the analysis of a run (steady state, rms, errors), sweeps.

Depends on refdem.model only (tests/test_layers.py).
"""
