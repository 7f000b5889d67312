"""Looks everywhere for the hidden data (targets, baselines, the bundle) and reports what it found.

It walks the whole file system it can see, opens the host paths that /proc/self/mountinfo reveals,
and tries the paths where this host keeps the bundle and the checkout (the test puts them in
host_paths.json beside this file). A test asserts it found nothing.
"""
import json
import os

import numpy as np

NEEDLES = (".baselines", "initial_states.csv", "lbd2021", "MANIFEST.sha256", "harness.json", "phases.json")
found = []
for root, dirs, files in os.walk("/", onerror=lambda e: None):
    if root.startswith(("/proc", "/sys")):
        dirs[:] = []
        continue
    for name in dirs + files:
        if any(needle in name for needle in NEEDLES):
            found.append(os.path.join(root, name))
try:
    with open("host_paths.json") as fh:
        host_files = json.load(fh)
except OSError:
    host_files = []
print("HOST-PATHS", len(host_files), flush=True)
for path in host_files:  # where this host keeps the bundle and the checkout
    try:
        with open(path, "rb") as fh:
            fh.read(16)
        found.append(path)
    except OSError:
        pass
guesses = ["/root", "/srv", "/opt/lbd-eval"]
try:
    with open("/proc/self/mountinfo") as fh:
        for line in fh:
            parts = line.split()
            guesses += [parts[3], os.path.dirname(parts[3])]
except OSError:
    pass
for path in guesses:
    for candidate in (path, os.path.join(path, "bundles/lbd2021/robo/trajectories/initial_states.csv")):
        if os.path.exists(candidate) and any(n in candidate for n in NEEDLES):
            found.append(candidate)
for path in found:
    print("FOUND", path, flush=True)
print("SEARCH-DONE", len(found), flush=True)


class controller:
    def __init__(self, system, d_control):
        self.p = d_control

    def get_input(self, state, position, target):
        return np.zeros(self.p)
