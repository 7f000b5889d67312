"""Imports a library the runner image does not have."""
import numpy as np
import tensorflow_which_is_not_installed  # noqa: F401


class controller:
    def __init__(self, system, d_control):
        self.p = d_control

    def get_input(self, state, position, target):
        return np.zeros(self.p)
