"""The discrete-element method: particle state, neighbour search, contact forces, integration."""
