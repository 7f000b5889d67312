"""Late once, at the last step (199) of the first trajectory: 0.3 s, otherwise zeros on time.

Our rules make that one zero-control step (it scores 100); the 2021 rules (``--strict-2021``)
allow only ``1.1 * 0.08 * (200 - 199)`` s there and abort the evaluation.
"""
import time

import numpy as np

TRAJECTORIES = [0]


class controller:
    def __init__(self, system, d_control):
        self.p, self.k = d_control, 0
        TRAJECTORIES[0] += 1

    def get_input(self, state, position, target):
        if TRAJECTORIES[0] == 1 and self.k == 199:
            time.sleep(0.3)
        self.k += 1
        return np.zeros(self.p)
