"""Answers one number too many."""
import numpy as np


class controller:
    def __init__(self, system, d_control):
        self.p = d_control

    def get_input(self, state, position, target):
        return np.zeros(self.p + 1)
