"""Experiments built from the library's pieces: a residual on any base, the quickstart pipeline."""
