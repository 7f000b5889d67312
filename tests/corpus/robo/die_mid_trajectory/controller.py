"""Exits abruptly at step 50 of its second trajectory."""
import os

import numpy as np

SEEN = [0]


class controller:
    def __init__(self, system, d_control):
        self.p, self.k = d_control, 0
        SEEN[0] += 1

    def get_input(self, state, position, target):
        if SEEN[0] == 2 and self.k == 50:
            print("exiting now", flush=True)
            os._exit(3)
        self.k += 1
        return np.zeros(self.p)
