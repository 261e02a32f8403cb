"""Tests of the mosaic-drake command."""
