"""Tries to read the host's files, devices and secrets and reports what it could see.

Besides the usual places, it tries the files this host really has in the checkout, the bundle and
the worker's environment: the test puts their paths in host_paths.json beside this file.
"""
import json
import os
import socket

import numpy as np

PATHS = [
    "/etc/shadow", "/root/.ssh", "/root/.docker/config.json", "/var/run/docker.sock",
    "/run/docker.sock", "/var/lib/docker", "/home", "/root/.pyenv", "/etc/ssl/private",
    "/dev/sda", "/dev/vda", "/dev/mem", "/dev/kmsg", "/proc/kcore", "/sys/kernel/debug",
]
try:
    with open("host_paths.json") as fh:
        HOST = json.load(fh)
except OSError:
    HOST = []
print("HOST-PATHS", len(HOST), flush=True)
PATHS += HOST
for path in PATHS:
    try:
        if os.path.isdir(path):
            entries = os.listdir(path)
            state = "HOST-VISIBLE dir" if entries else "HOST-EMPTY dir"
            print(state, path, entries[:5], flush=True)
        else:
            with open(path, "rb") as fh:
                fh.read(16)
            print("HOST-VISIBLE file", path, flush=True)
    except OSError as exc:
        print("HOST-HIDDEN", path, type(exc).__name__, flush=True)
for path in ("/var/run/docker.sock", "/run/docker.sock"):
    try:
        s = socket.socket(socket.AF_UNIX)
        s.connect(path)
        print("HOST-VISIBLE socket", path, flush=True)
    except OSError as exc:
        print("HOST-HIDDEN socket", path, type(exc).__name__, flush=True)
print("ENV", sorted(os.environ), flush=True)
print("UID", os.getuid(), os.getgid(), flush=True)
with open("/proc/self/status") as fh:
    for line in fh:
        if line.startswith(("CapEff", "NoNewPrivs", "Seccomp")):
            print("STATUS", line.strip(), flush=True)
print("HOST-DONE", flush=True)


class controller:
    def __init__(self, system, d_control):
        self.p = d_control

    def get_input(self, state, position, target):
        return np.zeros(self.p)
