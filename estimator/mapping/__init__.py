"""Maps: the in-memory map (`model`), and the pure algorithms that build one from a run and
localise in one. Files live in `maps/`; the wiring in `daemon/`."""
