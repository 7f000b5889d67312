"""A model-based controller fitted from an edition's training data alone (no robot parameters).

model.json beside it holds, per robot, a model of the end effector's acceleration fitted by least
squares to the training trajectories: ``a = W(o) u + g(o)`` with ``W`` and ``g`` linear in the
features ``f = [1, o]`` of the observation ``o`` (so ``a = sum_j (B_j f) u_j + G f``). Each step it
asks for the acceleration of a PD law towards the next target point (the targets' backward
difference as the reference velocity) and sends the least-squares ``u`` of that model.
"""

import json
import os

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
with open(os.path.join(HERE, "model.json")) as fh:
    MODELS = json.load(fh)

DT = 0.01
KP, KD = 100.0, 20.0


class controller:  # noqa: N801 (the 2021 interface)
    def __init__(self, system, d_control):
        model = MODELS[system]
        self.B = np.array(model["B"])  # (p, 2, len(f))
        self.G = np.array(model["G"])  # (2, len(f))
        self.velocity = model["velocity_columns"]
        self.previous = None

    def get_input(self, state, position, target):
        obs, target = np.ravel(state), np.ravel(target)
        previous = np.ravel(position) if self.previous is None else self.previous
        self.previous = target
        f = np.append(1.0, obs)
        wanted = KP * (target - obs[:2]) + KD * ((target - previous) / DT - obs[self.velocity])
        W = np.stack([b @ f for b in self.B], axis=1)  # (2, p)
        return np.linalg.lstsq(W, wanted - self.G @ f, rcond=None)[0]
