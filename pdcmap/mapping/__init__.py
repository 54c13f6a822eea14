"""pdcmap.mapping."""
