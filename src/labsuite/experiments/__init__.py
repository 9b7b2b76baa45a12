"""labsuite.experiments."""
