"""Measurements on run outputs."""
