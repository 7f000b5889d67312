"""Burns CPU in background threads all the time (hashing, which runs outside the interpreter
lock) and answers zeros at once: the CPU it burns counts against its own time, between steps
too, and it cannot reach any other evaluation's core."""
import hashlib
import threading

import numpy as np

BLOCK = b"x" * (1 << 20)


def _spin():
    while True:
        hashlib.sha256(BLOCK).digest()


for _ in range(4):
    threading.Thread(target=_spin, daemon=True).start()
print("BURNERS-STARTED", flush=True)


class controller:
    def __init__(self, system, d_control):
        self.p = d_control

    def get_input(self, state, position, target):
        return np.zeros(self.p)
