"""A participant-side wrapper in the 2021 style (written from SPEC.md 2.8): REP on ipc://socket.

Builds a new controller(system, d_control) whenever init is true and calls
get_input(state, position, target) with column vectors, sending the flattened result as JSON.
"""

import json

import numpy as np
import zmq

from controller import controller

context = zmq.Context()
socket = context.socket(zmq.REP)
socket.bind("ipc://socket")

ctrl = None
while True:
    message = json.loads(socket.recv())
    if message["init"]:
        ctrl = controller(message["system"], message["d_control"])
    state = np.array(message["state"]).reshape(-1, 1)
    position = np.array(message["position"]).reshape(-1, 1)
    target = np.array(message["target"]).reshape(-1, 1)
    u = np.asarray(ctrl.get_input(state, position, target)).flatten()
    socket.send(json.dumps(u.tolist()).encode())
