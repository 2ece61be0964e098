"""The paper's model, and nothing else: M. Saeki, "Analytical study of
multi-particle damping", J. Sound Vib. (2005), one named function per equation.

Imports only NumPy and SciPy, and nothing of refdem above it (tests/test_layers.py
checks it). docs/architecture.md has the table "paper equation -> function".

params, presets      the configuration (Table 1, the primary system, the cavities)
contact/             hertz (Eqs. 9-11, zeta(R)), damping (alpha <-> e), laws (Eqs. 4, 5, 13, 12), timestep
geometry             pair and wall geometry (Eqs. 6-8)
state                State (what the integrator advances); Scene (the configuration
                     turned into numbers, once: scene_from_configs) and ContactKind
neighbors            Verlet list of candidate pairs
forces               the one force function, composing the named laws
integrate            (init, step) pairs of the coupled system (Eqs. 1-3) and the one
                     step loop (Stepping, Observer, advance) that every run uses
energy               the energy ledger
impact               one binary collision through the same law of Eq. (4)
errors               SimulationError (a guard stopped a run), BedNotPrepared
"""
