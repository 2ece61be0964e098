"""Backends: the protocol a faster implementation provides, the NumPy reference,
a plain-loop implementation written for students, and the conformance kit that
checks any backend against the reference.

Depends on refdem.model and refdem.run (tests/test_layers.py).
"""
