"""The ``qref`` command: argument parsing, settings, terminal output, one module per group."""
