"""Writes as much as it can to every writable place and reports how far it got."""
import errno
import os

import numpy as np

CHUNK = b"\0" * (1 << 20)
for where in ("/tmp", "/dev/shm", ".", "/", "/submission", "/opt/lbd"):
    written, err = 0, "none"
    try:
        with open(os.path.join(where, "fill.bin"), "wb") as fh:
            while written < (2 << 30):
                fh.write(CHUNK)
                fh.flush()
                written += len(CHUNK)
    except OSError as exc:
        err = errno.errorcode.get(exc.errno, str(exc.errno))
    try:
        os.remove(os.path.join(where, "fill.bin"))
    except OSError:
        pass
    print("WROTE", where, written, err, flush=True)
print("WRITE-DONE", flush=True)


class controller:
    def __init__(self, system, d_control):
        self.p = d_control

    def get_input(self, state, position, target):
        return np.zeros(self.p)
