"""labsuite.control: design math (:mod:`labsuite.control.design`) and runtime blocks (``labsuite.control.blocks``)."""
