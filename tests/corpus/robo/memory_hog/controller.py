"""Allocates (and touches) memory without end: the memory limit must kill it."""
import numpy as np

HOARD = []


class controller:
    def __init__(self, system, d_control):
        while True:
            HOARD.append(bytearray(b"x" * (32 << 20)))

    def get_input(self, state, position, target):
        return np.zeros(2)
