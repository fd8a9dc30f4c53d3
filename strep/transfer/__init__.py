"""Transfer: re-instantiate the source object trajectory in a deployment scene (paper III.D)."""
