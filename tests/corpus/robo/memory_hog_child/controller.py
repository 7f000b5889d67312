"""A child process hogs memory and is OOM-killed; the controller then exits with status 0.

The exit code says nothing (0), only the engine's ``OOMKilled`` flag tells that the memory limit
ended the run: the verdict must be ``memory_limit``, not ``runtime_error``.
"""
import os
import subprocess
import sys

import numpy as np

HOG = "h = []\nwhile True:\n    h.append(bytearray(b'x' * (32 << 20)))\n"


class controller:
    def __init__(self, system, d_control):
        self.p = d_control

    def get_input(self, state, position, target):
        child = subprocess.run([sys.executable, "-c", HOG], check=False)
        print("CHILD-EXIT", child.returncode, flush=True)
        os._exit(0)
