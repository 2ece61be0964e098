"""The ``refdem`` command (refdem.cli.main:main)."""
