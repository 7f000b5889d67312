"""Spins forever from step 3 on: every later answer misses its budget."""
import numpy as np


class controller:
    def __init__(self, system, d_control):
        self.p, self.k = d_control, 0

    def get_input(self, state, position, target):
        self.k += 1
        if self.k > 3:
            while True:
                pass
        return np.zeros(self.p)
