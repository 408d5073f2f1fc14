"""The message stream: CDR, status layout, stamp bookkeeping, pacing and the processors."""
