"""Tests of core/ (modules, tick, symbols, the symbolic prior, learning)."""
