"""The simulated boat under the autopilot: the batched closed loop of certify and training, its end
conditions (Table 3.1), and the boat on a CAN bus.
"""
