"""The all-zero controller in the unchanged 2021 layout (its own wrapcontroller.py)."""

import numpy as np


class controller:
    def __init__(self, system, d_control):
        self.d_control = d_control

    def get_input(self, state, position, target):
        return np.zeros(self.d_control)
