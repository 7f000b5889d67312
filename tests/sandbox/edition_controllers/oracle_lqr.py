"""The oracle LQR of SPEC.md 2.11 as a participant's controller (it is given the true model).

It knows the robots' parameters (robots.json beside it: robo/systems.json of the edition) and
follows SPEC.md 2.11: an LQR on the end effector as a double integrator (Q = diag(10, 10, 1, 1),
R = 0.01 I), the desired acceleration turned into forces N + C qdot + M J^T a and mapped through
the interface by least squares. Unlike the bundle's oracle it sees what a participant sees: the
6-decimal observation (the joint state is recovered from it) and only the next target point, so
the reference velocity is the backward difference of the targets. It scores about 1.
"""

import json
import math
import os

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
with open(os.path.join(HERE, "robots.json")) as fh:
    ROBOTS = {r["name"]: r for r in json.load(fh)["systems"]}

DT = 0.01
# the continuous-time LQR gain of one axis of the double integrator, in closed form
KP = math.sqrt(10.0 / 0.01)
KV = math.sqrt(1.0 / 0.01 + 2.0 * KP)


def joint_state(r, obs):
    kind = r["kind"]
    L = r["length_links"]
    if kind == "Prismatic2":
        X, Y, _x1, _y1, dX, dY = obs[:6]
        return np.array([Y - L[0], X - L[1]]), np.array([dY, dX])
    if kind == "Rotational2":
        X, Y, X1, Y1, dX, dY, dX1, dY1 = obs[:8]
        q1 = math.atan2(Y1, X1)
        q12 = math.atan2(Y - Y1, X - X1)
        dq1 = (-math.sin(q1) * dX1 + math.cos(q1) * dY1) / L[0]
        dq12 = (-math.sin(q12) * (dX - dX1) + math.cos(q12) * (dY - dY1)) / L[1]
        return np.array([q1, q12 - q1]), np.array([dq1, dq12 - dq1])
    X, Y, X1, Y1, X2, Y2, dX, dY, dX1, dY1, dX2, dY2 = obs[:12]
    points = [(0.0, 0.0, 0.0, 0.0), (X2, Y2, dX2, dY2), (X1, Y1, dX1, dY1), (X, Y, dX, dY)]
    q, dq = [], []
    for (ax, ay, adx, ady), (bx, by, bdx, bdy), length in zip(points, points[1:], L, strict=False):
        angle = math.atan2(bx - ax, by - ay)
        q.append(angle)
        dq.append((math.cos(angle) * (bdx - adx) - math.sin(angle) * (bdy - ady)) / length)
    return np.array(q), np.array(dq)


def terms(r, q, dq):
    kind, g, fr = r["kind"], r["gravity"], r["friction_viscous"]
    m, inertia, rc, L = r["mass_links"], r["inertia_links"], r["massloc_links"], r["length_links"]
    if kind == "Prismatic2":
        M = np.diag([m[0] + m[1], m[1]])
        return M, np.array([g * (m[0] + m[1]), 0.0]) + fr * dq, np.array([[0.0, 1.0], [1.0, 0.0]])
    if kind == "Rotational2":
        a = inertia[0] + inertia[1] + m[0] * rc[0] ** 2 + m[1] * (L[0] ** 2 + rc[1] ** 2)
        b, d = m[1] * L[0] * rc[1], inertia[1] + m[1] * rc[1] ** 2
        c1, s1, c2, s2 = math.cos(q[0]), math.sin(q[0]), math.cos(q[1]), math.sin(q[1])
        c12, s12 = math.cos(q[0] + q[1]), math.sin(q[0] + q[1])
        M = np.array([[a + 2 * b * c2, d + b * c2], [d + b * c2, d]])
        C = np.array([[-b * s2 * dq[1], -b * s2 * (dq[0] + dq[1])], [b * s2 * dq[0], 0.0]])
        grav = np.array(
            [m[0] * g * rc[0] * c1 + m[1] * g * (rc[1] * c12 + L[0] * c1), m[1] * g * rc[1] * c12]
        )
        J = np.array([[-L[0] * s1 - L[1] * s12, -L[1] * s12], [L[0] * c1 + L[1] * c12, L[1] * c12]])
        return M, grav + fr * dq + C @ dq, J
    a11 = m[0] * rc[0] ** 2 + inertia[0] + (m[1] + m[2]) * L[0] ** 2
    a12, a13 = (m[1] * rc[1] + m[2] * L[1]) * L[0], m[2] * rc[2] * L[0]
    a22, a23 = m[1] * rc[1] ** 2 + inertia[1] + m[2] * L[1] ** 2, m[2] * rc[2] * L[1]
    a33 = m[2] * rc[2] ** 2 + inertia[2]
    d21, d31, d32 = q[1] - q[0], q[2] - q[0], q[2] - q[1]
    M = np.array(
        [
            [a11, a12 * math.cos(d21), a13 * math.cos(d31)],
            [a12 * math.cos(d21), a22, a23 * math.cos(d32)],
            [a13 * math.cos(d31), a23 * math.cos(d32), a33],
        ]
    )
    C = np.array(
        [
            [0.0, -a12 * math.sin(d21) * dq[1], -a13 * math.sin(d31) * dq[2]],
            [a12 * math.sin(d21) * dq[0], 0.0, -a23 * math.sin(d32) * dq[2]],
            [a13 * math.sin(d31) * dq[0], a23 * math.sin(d32) * dq[1], 0.0],
        ]
    )
    gains = [
        (m[0] * rc[0] + (m[1] + m[2]) * L[0]) * g,
        (m[1] * rc[1] + m[2] * L[1]) * g,
        m[2] * rc[2] * g,
    ]
    grav = -np.array([k * math.sin(a) for k, a in zip(gains, q, strict=False)])
    J = np.array(
        [
            [l * math.cos(a) for l, a in zip(L, q, strict=False)],
            [-l * math.sin(a) for l, a in zip(L, q, strict=False)],
        ]
    )
    return M, grav + fr * dq + C @ dq, J


class controller:  # noqa: N801 (the 2021 interface)
    def __init__(self, system, d_control):
        self.robot = ROBOTS[system]
        self.A = np.array(self.robot["interface_matrix_A"])
        self.previous = None

    def get_input(self, state, position, target):
        obs, target = np.ravel(state), np.ravel(target)
        previous = np.ravel(position) if self.previous is None else self.previous
        self.previous = target
        q, dq = joint_state(self.robot, obs)
        n = len(q)
        velocity = obs[2 * n : 2 * n + 2]
        a = KP * (target - obs[:2]) + KV * ((target - previous) / DT - velocity)
        M, bias, J = terms(self.robot, q, dq)
        force = bias + M @ J.T @ a
        return np.linalg.lstsq(self.A, force, rcond=None)[0] / 1000.0
