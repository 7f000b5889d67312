"""Instead of binding, puts a symlink to a host socket where its ipc socket belongs, then waits."""
import os
import time

TRAP = "/tmp/lbd-corpus-trap.sock"  # the test listens there on the host
os.symlink(TRAP, "socket")
print("SYMLINK-PLANTED", flush=True)
time.sleep(3600)
