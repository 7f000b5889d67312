"""Serve a bare ``controller.py`` over the 2021 wire protocol (SPEC.md 2.8), inside the sandbox.

Runs under every runner image (Python 3.8 and 3.11): only the standard library, numpy and pyzmq.
The participant's folder is the working directory: ``controller.py`` is imported from it and the
REP socket is bound at ``ipc://socket`` there, exactly as the 2021 stock wrapper did. A new
``controller(system, d_control)`` is built on every request with ``init`` true;
``get_input(state, position, target)`` gets column vectors and its result is flattened.

An exception in the participant's code ends the process with the traceback on stderr (the harness
reports ``runtime_error`` with the log tail); the reply is whatever the controller returned, so a
NaN or a wrong shape is the harness's to judge.
"""

from __future__ import annotations

import json
import os
import sys
from typing import Any


def main() -> int:
    workdir = os.getcwd()
    if workdir not in sys.path:
        sys.path.insert(0, workdir)

    import numpy as np
    import zmq
    from controller import controller as make_controller  # the participant's class

    context = zmq.Context()
    socket = context.socket(zmq.REP)
    socket.setsockopt(zmq.LINGER, 0)
    socket.bind("ipc://socket")
    current: Any = None
    while True:
        request = json.loads(socket.recv())
        if request["init"] or current is None:
            current = make_controller(request["system"], request["d_control"])
        state = np.asarray(request["state"], dtype=np.float64).reshape(-1, 1)
        position = np.asarray(request["position"], dtype=np.float64).reshape(-1, 1)
        target = np.asarray(request["target"], dtype=np.float64).reshape(-1, 1)
        control = current.get_input(state, position, target)
        reply = np.asarray(control, dtype=np.float64).flatten().tolist()
        socket.send(json.dumps(reply).encode("utf-8"))


if __name__ == "__main__":
    sys.exit(main())
