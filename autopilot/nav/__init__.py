"""Geography: WGS-84 positions in a local ENU tangent plane, and route files. Imports nothing else
of autopilot.
"""
