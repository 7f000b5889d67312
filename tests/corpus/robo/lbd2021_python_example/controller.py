"""Written for the corpus in the layout of the 2021 organizers' Python example (not its code):
start.sh runs `exec python3 -u controller.py`; the script binds ipc://socket itself, answers with
zero control and prints several lines on every step."""

import json

import numpy as np
import zmq

context = zmq.Context()
socket = context.socket(zmq.REP)
socket.bind("ipc://socket")
print("EXAMPLE-READY listening on ipc://socket")
step = 0
while True:
    request = json.loads(socket.recv())
    if request["init"]:
        step = 0
        print("new trajectory for", request["system"], "with", request["d_control"], "controls")
    state = np.array(request["state"])
    target = np.array(request["target"])
    control = np.zeros(request["d_control"])
    print("step", step, "state", np.round(state, 3).tolist())
    print("step", step, "target", target.tolist(), "position", request["position"])
    print("step", step, "control", control.tolist())
    socket.send(json.dumps(control.tolist()).encode())
    step += 1
