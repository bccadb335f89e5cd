"""The boat's CAN bus: the NMEA 2000 codec, the drive-command DBC with its end-to-end protection,
and opening a python-can bus. Imports nothing else of autopilot.
"""
