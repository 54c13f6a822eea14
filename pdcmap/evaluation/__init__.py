"""pdcmap.evaluation."""
