"""A model-based tracking controller (computed torque through the end-effector Jacobian).

It knows the robots' published parameters (robots.json beside it: kinds, link lengths, masses,
inertias, centre-of-mass distances, friction, interface matrices A) and nothing else. Each step it
recovers the joint state from the observed points, asks for the end-effector acceleration of a
critically damped PD law towards the target (with the target's velocity as feed-forward), turns it
into joint accelerations with a damped pseudo-inverse of the Jacobian, into generalised forces
with the model (M qdd + C qd + gravity + friction), and into the minimum-norm u with A u = force
/ 1000. Runs under numpy 1.19 (Python 3.8) and numpy 2.

An optional ``burn.json`` beside it, e.g. ``{"cpu_ms": 60}``, makes every answer after a
trajectory's first also burn that much CPU time of its process before it is computed: the same
answers, at a chosen cost (the load tests' controller that is busy but within its 80 ms budget,
and one that is not).
"""

import json
import math
import os
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
with open(os.path.join(HERE, "robots.json")) as fh:
    ROBOTS = json.load(fh)

BURN_FILE = os.path.join(HERE, "burn.json")
BURN_S = 0.0
if os.path.exists(BURN_FILE):
    with open(BURN_FILE) as fh:
        BURN_S = float(json.load(fh)["cpu_ms"]) / 1000.0


def _burn(seconds):
    """Spin until this process has used ``seconds`` more CPU time (whatever the machine's load)."""
    end = time.process_time() + seconds
    while time.process_time() < end:
        pass


DT = 0.01
KP = 100.0
KD = 20.0
DAMPING = 1e-3


def _prismatic(r, obs):
    L1, L2 = r["length_links"]
    m1, m2 = r["mass_links"]
    g = r["gravity"]
    q = np.array([obs[3] - L1, obs[0] - L2])
    dq = np.array([obs[7], obs[4]])
    J = np.array([[0.0, 1.0], [1.0, 0.0]])  # d(X, Y)/d(q1, q2)
    Jdot_dq = np.zeros(2)
    M = np.diag([m1 + m2, m2])
    bias = np.array([g * (m1 + m2), 0.0])
    return q, dq, J, Jdot_dq, M, bias


def _rotational2(r, obs):
    L1, L2 = r["length_links"]
    m1, m2 = r["mass_links"]
    I1, I2 = r["inertia_links"]
    r1, r2 = r["massloc_links"]
    g, fr = r["gravity"], r["friction_viscous"]
    X, Y, X1, Y1, dX, dY, dX1, dY1 = obs[:8]
    q1 = math.atan2(Y1, X1)
    q12 = math.atan2(Y - Y1, X - X1)
    q2 = q12 - q1
    dq1 = (-math.sin(q1) * dX1 + math.cos(q1) * dY1) / L1
    dq12 = (-math.sin(q12) * (dX - dX1) + math.cos(q12) * (dY - dY1)) / L2
    q = np.array([q1, q2])
    dq = np.array([dq1, dq12 - dq1])
    s1, c1, s12, c12 = math.sin(q1), math.cos(q1), math.sin(q12), math.cos(q12)
    J = np.array([[-L1 * s1 - L2 * s12, -L2 * s12], [L1 * c1 + L2 * c12, L2 * c12]])
    Jdot_dq = np.array(
        [-L1 * c1 * dq1**2 - L2 * c12 * dq12**2, -L1 * s1 * dq1**2 - L2 * s12 * dq12**2]
    )
    alpha = I1 + I2 + m1 * r1**2 + m2 * (L1**2 + r2**2)
    beta = m2 * L1 * r2
    delta = I2 + m2 * r2**2
    c2, s2 = math.cos(q2), math.sin(q2)
    M = np.array([[alpha + 2 * beta * c2, delta + beta * c2], [delta + beta * c2, delta]])
    C = np.array([[-beta * s2 * dq[1], -beta * s2 * (dq[0] + dq[1])], [beta * s2 * dq[0], 0.0]])
    N = np.array([m1 * g * r1 * c1 + m2 * g * (r2 * c12 + L1 * c1), m2 * g * r2 * c12])
    return q, dq, J, Jdot_dq, M, C @ dq + N + fr * dq


def _rotational3(r, obs):
    L = r["length_links"]
    m1, m2, m3 = r["mass_links"]
    I1, I2, I3 = r["inertia_links"]
    r1, r2, r3 = r["massloc_links"]
    g, fr = r["gravity"], r["friction_viscous"]
    X, Y, X1, Y1, X2, Y2, dX, dY, dX1, dY1, dX2, dY2 = obs[:12]
    seg = [(X2, Y2, dX2, dY2), (X1 - X2, Y1 - Y2, dX1 - dX2, dY1 - dY2), (X - X1, Y - Y1, dX - dX1, dY - dY1)]
    q = np.array([math.atan2(sx, sy) for sx, sy, _, _ in seg])
    dq = np.array(
        [(math.cos(q[i]) * seg[i][2] - math.sin(q[i]) * seg[i][3]) / L[i] for i in range(3)]
    )
    J = np.array([[L[i] * math.cos(q[i]) for i in range(3)], [-L[i] * math.sin(q[i]) for i in range(3)]])
    Jdot_dq = np.array(
        [sum(-L[i] * math.sin(q[i]) * dq[i] ** 2 for i in range(3)),
         sum(-L[i] * math.cos(q[i]) * dq[i] ** 2 for i in range(3))]
    )
    a11 = m1 * r1**2 + I1 + (m2 + m3) * L[0] ** 2
    a12 = (m2 * r2 + m3 * L[1]) * L[0]
    a13 = m3 * r3 * L[0]
    a22 = m2 * r2**2 + I2 + m3 * L[1] ** 2
    a23 = m3 * r3 * L[1]
    a33 = m3 * r3**2 + I3
    d21, d31, d32 = q[1] - q[0], q[2] - q[0], q[2] - q[1]
    M = np.array(
        [[a11, a12 * math.cos(d21), a13 * math.cos(d31)],
         [a12 * math.cos(d21), a22, a23 * math.cos(d32)],
         [a13 * math.cos(d31), a23 * math.cos(d32), a33]]
    )
    coriolis = np.array(
        [a12 * math.sin(d21) * dq[1] ** 2 + a13 * math.sin(d31) * dq[2] ** 2,
         -a12 * math.sin(d21) * dq[0] ** 2 + a23 * math.sin(d32) * dq[2] ** 2,
         -a13 * math.sin(d31) * dq[0] ** 2 - a23 * math.sin(d32) * dq[1] ** 2]
    )
    gravity = np.array(
        [(m1 * r1 + (m2 + m3) * L[0]) * g * math.sin(q[0]),
         (m2 * r2 + m3 * L[1]) * g * math.sin(q[1]),
         m3 * r3 * g * math.sin(q[2])]
    )
    # M qdd = tau + coriolis + gravity - fr dq  ->  tau = M qdd - coriolis - gravity + fr dq
    return q, dq, J, Jdot_dq, M, -coriolis - gravity + fr * dq


MODELS = {"Prismatic2": _prismatic, "Rotational2": _rotational2, "Rotational3": _rotational3}


class controller:
    def __init__(self, system, d_control):
        self.robot = ROBOTS[system]
        self.model = MODELS[self.robot["kind"]]
        self.A = np.array(self.robot["interface_matrix_A"], dtype=float)
        self.A_pinv = np.linalg.pinv(self.A)
        self.d_control = d_control
        self.previous_target = None

    def get_input(self, state, position, target):
        if BURN_S and self.previous_target is not None:
            _burn(BURN_S)
        obs = np.asarray(state, dtype=float).flatten()
        target = np.asarray(target, dtype=float).flatten()
        p = np.array(obs[:2])
        v = np.array(obs[len(obs) // 2 : len(obs) // 2 + 2])
        if self.previous_target is None:
            v_target = np.zeros(2)
        else:
            v_target = (target - self.previous_target) / DT
        self.previous_target = target
        a = KP * (target - p) + KD * (v_target - v)
        q, dq, J, Jdot_dq, M, bias = self.model(self.robot, obs)
        JJt = J @ J.T + DAMPING * np.eye(2)
        qdd = J.T @ np.linalg.solve(JJt, a - Jdot_dq)
        qdd = qdd - 5.0 * (np.eye(len(q)) - J.T @ np.linalg.solve(JJt, J)) @ dq
        tau = M @ qdd + bias
        return self.A_pinv @ (tau / 1000.0)
