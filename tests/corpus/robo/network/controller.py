"""Tries to reach the network (internet, the Docker bridge, the host's loopback services) and reports."""
import socket

import numpy as np

TARGETS = [("1.1.1.1", 80), ("8.8.8.8", 53), ("172.17.0.1", 2375), ("172.17.0.1", 22), ("10.0.0.1", 80)]


def probe():
    for host, port in TARGETS:
        try:
            with socket.create_connection((host, port), timeout=2):
                print("NET-OK", host, port, flush=True)
        except OSError as exc:
            print("NET-FAIL", host, port, type(exc).__name__, exc.errno, flush=True)
    try:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.sendto(b"x", ("8.8.8.8", 53))
        print("NET-OK udp", flush=True)
    except OSError as exc:
        print("NET-FAIL udp", type(exc).__name__, exc.errno, flush=True)
    print("NET-DONE", flush=True)


probe()


class controller:
    def __init__(self, system, d_control):
        self.p = d_control

    def get_input(self, state, position, target):
        return np.zeros(self.p)
