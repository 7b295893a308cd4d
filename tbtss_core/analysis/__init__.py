"""Analyses built on the core's models (linear stability of the 3D vehicle)."""
