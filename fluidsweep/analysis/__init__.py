"""Measurements on run outputs (packing, mixing, u_mf), a study's derived tables (`derived`), and the
report's figures (`figures`, assembled by `report`)."""
