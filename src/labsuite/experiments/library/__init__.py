"""The experiment kinds (one module per group of the guide's and the paper's items)."""
