"""Sleeps in its constructor (which runs on the first request) far past the first-answer budget."""
import time

import numpy as np


class controller:
    def __init__(self, system, d_control):
        time.sleep(3600)
        self.p = d_control

    def get_input(self, state, position, target):
        return np.zeros(self.p)
