"""The real-time drive loop of `ap drive`: its configuration, inputs, failsafes, clock, keyboard,
log and command line.
"""
