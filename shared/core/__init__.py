"""Pure core: numpy and the standard library only (no I/O, clocks or transport)."""
