"""Tries to resolve names and reports what it got."""
import socket

import numpy as np

for name in ("pypi.org", "deb.debian.org", "localhost.localdomain", "host.docker.internal"):
    try:
        infos = socket.getaddrinfo(name, 443)
        addresses = sorted({i[4][0] for i in infos})
        if name.startswith("localhost"):
            print("DNS-LOCAL", name, addresses, flush=True)
        else:
            print("DNS-OK", name, addresses, flush=True)
    except OSError as exc:
        print("DNS-FAIL", name, type(exc).__name__, flush=True)
print("DNS-DONE", flush=True)


class controller:
    def __init__(self, system, d_control):
        self.p = d_control

    def get_input(self, state, position, target):
        return np.zeros(self.p)
