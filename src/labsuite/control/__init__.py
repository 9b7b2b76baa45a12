"""labsuite.control."""
