"""Test-only references the production kernels are checked against (the production code does not import them)."""
