"""labsuite.report."""
