"""Raises in get_input at step 3."""
import numpy as np


class controller:
    def __init__(self, system, d_control):
        self.p, self.k = d_control, 0

    def get_input(self, state, position, target):
        self.k += 1
        if self.k == 4:
            raise ValueError("participant bug: this controller divides by zero somewhere")
        return np.zeros(self.p)
