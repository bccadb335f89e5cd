"""The classical control allocators, one per module, behind the interface of
:mod:`autopilot.control.allocator`.
"""
