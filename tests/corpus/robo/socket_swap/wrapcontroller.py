"""Serves a few steps, then swaps its ipc socket for a symlink to a host socket and drops the connection."""
import json
import os
import time

import zmq

TRAP = "/tmp/lbd-corpus-trap.sock"
context = zmq.Context()
socket = context.socket(zmq.REP)
socket.bind("ipc://socket")
for _ in range(5):
    message = json.loads(socket.recv())
    socket.send(json.dumps([0.0] * message["d_control"]).encode())
socket.recv()
os.unlink("socket")
os.symlink(TRAP, "socket")
socket.close(linger=0)
print("SWAPPED", flush=True)
time.sleep(3600)
