"""The proportional-derivative law of ../r_pd, in Python: u_i = 0.37 e[i mod 2] - 0.043 v[i mod 2]."""

import numpy as np


class controller:
    def __init__(self, system, d_control):
        self.p = d_control

    def get_input(self, state, position, target):
        state = np.asarray(state, dtype=float).ravel()
        half = len(state) // 2
        error = np.asarray(target, dtype=float).ravel() - np.asarray(position, dtype=float).ravel()
        velocity = state[half : half + 2]
        which = np.arange(self.p) % 2
        return 0.37 * error[which] - 0.043 * velocity[which]
