"""``refdem bench`` and its studies: the speed of a step and the timing harness
every study shares (speed: Stepper, time_interleaved, study_main), speed against
error (precision), what each shortcut saves (shortcuts) and refdem against LAMMPS
(lammps).

Depends on refdem.model, refdem.run, refdem.backends, refdem.interop and
refdem.figures (tests/test_layers.py); nothing in them patches the model.
"""
