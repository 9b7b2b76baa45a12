"""labsuite.grading."""
