"""Tests of storage/ (teacher files, outputs that lose nothing)."""
