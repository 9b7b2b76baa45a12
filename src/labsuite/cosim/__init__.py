"""labsuite.cosim."""
