"""Ignores SIGTERM (and SIGINT) and then hangs: stopping it must not depend on its cooperation."""
import signal
import time

import numpy as np

signal.signal(signal.SIGTERM, signal.SIG_IGN)
signal.signal(signal.SIGINT, signal.SIG_IGN)


class controller:
    def __init__(self, system, d_control):
        self.p, self.k = d_control, 0

    def get_input(self, state, position, target):
        self.k += 1
        if self.k > 5:
            time.sleep(3600)
        return np.zeros(self.p)
