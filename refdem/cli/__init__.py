"""The ``refdem`` command (refdem.cli.main:main; ``python -m refdem``).

One module per subcommand (run, sweep, figure, table, bench, conformance,
export_lammps), the configuration options they share (config_args) and the
parallel ones (parallel); main builds the parser and dispatches. The CLI
parses, calls the run layer and prints: it computes no physics.
"""
