"""Re-implementations of the baselines' planners (NovaFlow-style, Dream2Flow-style).

These are faithful re-implementations of what the public code and papers describe (see
the design's BASELINES.md), not the original software.
"""
