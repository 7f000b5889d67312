"""Slams a prismatic arm from one joint limit to the other (full force, sign flipped every three
steps) until the integration at the wall crawls in steps of a fraction of a microsecond: the
simulator's work bound per step stops it."""


class controller:
    def __init__(self, system, d_control):
        self.p, self.k = d_control, 0

    def get_input(self, state, position, target):
        sign = 1.0 if (self.k // 3) % 2 == 0 else -1.0
        self.k += 1
        return [sign * 1e6] * self.p
