"""The live commands (``qref run``, ``qref hil``) and ``qref record``, over one runner."""
