"""Loading models: MJCF plus ``pneumatics.toml``, joint kinds, and the checks before a run."""
