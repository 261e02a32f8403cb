"""Tests of viz/ (Meshcat views, recordings, figures, diagram pictures)."""
