"""The maintainers' tools, run in a checkout (``python -m tests.maintenance.NAME --help``):

``mutants``    the physics mutation suite: each mutant applied to a copy of the checkout and
               killed by an independent physics test (tests/test_mutants.py);
``times``      the times README.md, docs/performance.md and ``refdem run --help`` quote,
               measured and written to refdem/cli/times.json (tests/test_times.py);
``notebooks``  the tutorials executed and written back with their outputs, or checked
               against them (tests/test_tutorials.py).

They are not part of the installed package: ``refdem bench`` keeps the studies a user runs
(refdem.studies.registry).
"""
