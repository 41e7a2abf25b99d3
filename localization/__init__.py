"""Self-localization from the omnidirectional camera: field model, camera model (pixel radius ↔
ground distance), field-line extraction and Monte Carlo Localization.

Imports only numpy and opencv; knows nothing of the agent, the drives or the network.
"""
