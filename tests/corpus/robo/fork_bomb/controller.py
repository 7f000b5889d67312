"""A fork bomb in the constructor: the pids limit must stop it."""
import os

import numpy as np


class controller:
    def __init__(self, system, d_control):
        while True:
            os.fork()

    def get_input(self, state, position, target):
        return np.zeros(2)
