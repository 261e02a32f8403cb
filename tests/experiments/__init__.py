"""Tests of experiments/ (swing-up, observe, imitate, sweep, study, search, claims, priors)."""
