"""pdcmap.completion."""
