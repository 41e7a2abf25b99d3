"""Programs around the agent: plots of the formation, the fleet simulation launcher and the field
calibration tool. Thin command-line layers over the library code.
"""
