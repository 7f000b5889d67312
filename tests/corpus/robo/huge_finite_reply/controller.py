"""Answers a finite 1e305 at step 3 of every trajectory, zero otherwise.

numpy's rounding to 6 decimals overflows for it (1e305 * 1e6): the reply must stay finite, be
simulated (the force is clipped) and give a finite score; the control cost overflows to infinity
and must reach JSON as null, never as ``Infinity``.
"""

import numpy as np


class controller:
    def __init__(self, system, d_control):
        self.p, self.k = d_control, 0

    def get_input(self, state, position, target):
        u = np.zeros(self.p)
        if self.k == 3:
            u[0] = 1e305
        self.k += 1
        return u
