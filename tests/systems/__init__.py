"""Tests of systems/ (the Drake systems: mixer, MOSAIC as one component, the batched engine)."""
