"""MCAP logging with Foxglove schemas, for certify and drive runs. Imports nothing else of
autopilot.
"""
