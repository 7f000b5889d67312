"""Late once (0.25 s at step 10 of the first trajectory), otherwise on time.

The answer at step k is k * 1e-6 in the first entry (a control too small to matter), so a test can
check that the late answer was discarded and every other step got its own answer, not a stale one.
"""
import time

import numpy as np

TRAJECTORIES = [0]


class controller:
    def __init__(self, system, d_control):
        self.p, self.k = d_control, 0
        TRAJECTORIES[0] += 1

    def get_input(self, state, position, target):
        k = self.k
        self.k += 1
        if TRAJECTORIES[0] == 1 and k == 10:
            time.sleep(0.25)
        u = np.zeros(self.p)
        u[0] = k * 1e-6
        return u
