"""Self-localization from the omnidirectional camera: field model, camera model (pixel radius ↔
ground distance), field-line extraction and Monte Carlo Localization.

Imports only numpy, opencv and its own C loops (`_kernels.c`, built by `pip install`); knows
nothing of the agent, the drives or the network.
"""
