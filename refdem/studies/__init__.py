"""``refdem bench`` and its studies: one timing harness (harness), the speed of a
step (speed), speed against error (precision), what each shortcut saves (shortcuts)
and refdem against LAMMPS (lammps).

Depends on refdem.model, refdem.run, refdem.backends, refdem.interop and
refdem.figures (tests/test_layers.py); nothing in them patches the model.
"""
