"""Particle-gas coupling: void fraction, interpolation to particles, momentum exchange (PHYSICS.md 6)."""
