"""Geometry: SE(3)/SO(3) helpers and the numpy target geometry type."""
