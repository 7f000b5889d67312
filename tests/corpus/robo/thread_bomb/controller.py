"""Starts threads without end: the pids limit (threads count) must stop it."""
import threading
import time

import numpy as np


class controller:
    def __init__(self, system, d_control):
        n = 0
        while True:
            threading.Thread(target=time.sleep, args=(3600,), daemon=True).start()
            n += 1
            if n % 16 == 0:
                print("threads started:", n, flush=True)

    def get_input(self, state, position, target):
        return np.zeros(2)
