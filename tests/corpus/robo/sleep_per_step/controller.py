"""Answers promptly for 10 steps, then sleeps 0.3 s per step: past the per-step budget."""
import time

import numpy as np


class controller:
    def __init__(self, system, d_control):
        self.p, self.k = d_control, 0

    def get_input(self, state, position, target):
        self.k += 1
        if self.k > 10:
            time.sleep(0.3)
        return np.zeros(self.p)
