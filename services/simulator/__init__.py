"""A simulated fleet of workers publishing ``PoseSample``s (for demos and tests)."""
