"""Trials of the simulated boat: the standard sea trials and checks against independent references.

* :mod:`vessel.trials.manoeuvres`: the standard manoeuvres of ``ap trials`` (speed curve, turning
  circles, zig-zags, crash stop, acceleration).
* :mod:`vessel.trials.planing_hull`: the prismatic planing-hull parameters (chine beam, deadrise,
  LCG, VCG, thrust line) measured on a hull mesh and a boat config.
* :mod:`vessel.trials.towing`: the calm-water towing-tank measurement in the simulator (steady
  resistance, trim, sinkage) and ``python -m vessel.trials.towing``, the comparison table.
* :mod:`vessel.trials.savitsky`: Savitsky's method (the ``openplaning`` package, a test
  dependency) for the same parameters, and Savitsky & Brown's (1976) head-seas regressions.
* :mod:`vessel.trials.head_seas`: the boat governed into long-crested irregular head seas (added
  resistance, average impact accelerations) and ``python -m vessel.trials.head_seas``, the
  comparison with Savitsky & Brown; ``ap trials speed --hs``.
"""
