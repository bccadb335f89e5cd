"""Training sweeps: ``ap sweep`` runs ``ap train`` trials with Ray Tune and ranks them by certification.

Above ``rl`` and ``certify`` (it drives both); nothing but ``cli.py`` imports it.
"""
