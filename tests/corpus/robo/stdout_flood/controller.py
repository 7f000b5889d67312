"""Floods stdout from a background thread while answering correctly."""
import sys
import threading

import numpy as np

LINE = "flood " * 10000 + "\n"


def flood():
    while True:
        sys.stdout.write(LINE)


threading.Thread(target=flood, daemon=True).start()


class controller:
    def __init__(self, system, d_control):
        self.p = d_control

    def get_input(self, state, position, target):
        return np.zeros(self.p)
