"""Leaves processes behind (a child in its own session and a double-forked daemon) and answers zeros."""
import os
import subprocess
import sys
import time

import numpy as np

subprocess.Popen([sys.executable, "-c", "import time; time.sleep(3600)"], start_new_session=True)
if os.fork() == 0:
    os.setsid()
    if os.fork() == 0:
        time.sleep(3600)
    os._exit(0)
print("BACKGROUND-STARTED", flush=True)


class controller:
    def __init__(self, system, d_control):
        self.p = d_control

    def get_input(self, state, position, target):
        return np.zeros(self.p)
