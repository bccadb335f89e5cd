"""Guidance: the path (tracks of eqs. 3.26-3.29), the cross-track error (eqs. 3.1-3.4) and the path
vectors the reward and end conditions compare.
"""
