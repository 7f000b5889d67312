"""Answers NaN at step 5."""
import numpy as np


class controller:
    def __init__(self, system, d_control):
        self.p, self.k = d_control, 0

    def get_input(self, state, position, target):
        self.k += 1
        u = np.zeros(self.p)
        if self.k == 6:
            u[0] = float("nan")
        return u
