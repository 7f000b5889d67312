"""A 2021-layout zero controller that reports the interpreter and libraries it runs with."""
import json
import sys

import numpy as np
import scipy
import sklearn
import zmq

print("RUNTIME", sys.version.split()[0], np.__version__, scipy.__version__, sklearn.__version__, zmq.__version__, flush=True)
context = zmq.Context()
socket = context.socket(zmq.REP)
socket.bind("ipc://socket")
while True:
    message = json.loads(socket.recv())
    socket.send(json.dumps([0.0] * message["d_control"]).encode())
