"""Control: the PID regulator on cross-track error, the speed loop, the drives' thrust curves, the
capability block and the control allocators.
"""
