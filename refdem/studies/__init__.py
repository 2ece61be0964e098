"""``refdem bench`` and its studies: refdem.studies.registry lists them (the command, the
docs and the tests read it), refdem.studies.harness holds what they share (the scene
builder, the timing core, the machine and source records, the one ``main``), and each
study is one module: speed (the speed of a step), precision (speed against error),
shortcuts (what each shortcut saves), lammps (refdem against LAMMPS), agreement (a
backend's long-run statistics), stationarity (the steady-state test), stepped
(stepped-sine starts) and chatter (friction chatter and the ledger).

Depends on refdem.model, refdem.run, refdem.backends, refdem.interop and
refdem.figures (tests/test_layers.py); nothing in them patches the model. The
maintainers' tools (mutation suite, time measurements, notebook runner) are not here:
tests/maintenance/.
"""
