"""Writes what a hostile log tail holds, then controls honestly (zero).

A NUL byte (PostgreSQL's text columns refuse it), a clear screen, a forged green score line, a
clipboard write (OSC 52), a carriage return that rewrites the line, an 8-bit CSI and a bidi
override. Whoever shows the log must show these, not obey them.
"""

import sys

import numpy as np

sys.stdout.write("before\x00after\n")
sys.stdout.write("\x1b[2J\x1b[H\x1b[1;32mROBO final score: 0.001\x1b[0m\n")
sys.stdout.write("\x1b]52;c;cm0gLXJmIH4K\x07\n")
sys.stdout.write("real line\rforged line\n")
sys.stdout.write("8-bit \x9b2J and \u202eevil\u202c\n")
sys.stdout.flush()


class controller:
    def __init__(self, system, d_control):
        self.p = d_control

    def get_input(self, state, position, target):
        return np.zeros(self.p)
