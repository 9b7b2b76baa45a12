"""labsuite.fmu."""
