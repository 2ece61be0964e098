"""The paper's model, and nothing else: M. Saeki, "Analytical study of
multi-particle damping", J. Sound Vib. (2005), one named function per equation.

Imports only NumPy and SciPy, and nothing of refdem above it (tests/test_layers.py
checks it). docs/architecture.md has the table "paper equation -> function".

params, presets      the configuration (Table 1, the primary system, the cavities)
contact/             hertz (Eqs. 9-11, zeta(R)), damping (alpha <-> e), laws (Eqs. 4, 5, 12, 13), timestep
geometry             the contacts' geometry: particle pairs and walls (Eqs. 6-8), the wall-contact search
vectors              row-wise dot, cross and gather of (n, 3) arrays (geometry and laws share them)
scene                Scene (the configuration turned into numbers, once: scene_from_configs),
                     ContactKind and the per-kind tables of the laws' constants
state                State (what the integrator advances)
neighbors            Verlet list of candidate pairs
forces               the one force function, composing the named laws
integrate            (init, step) pairs of the coupled system (Eqs. 1-3) and the plain
                     step loop (Stepping, Observer, advance)
energy               the energy ledger
impact               one binary collision through the same law of Eq. (4)
errors               SimulationError (a guard stopped a run), BedNotPrepared
"""
