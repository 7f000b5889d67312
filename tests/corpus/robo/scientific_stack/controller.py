"""An honest controller that leans on the scientific stack, to show the seccomp profile leaves it be.

At construction it fits scikit-learn models (one with joblib worker processes), solves with SciPy
(LAPACK, an ODE, an optimiser), runs an ONNX Runtime query, uses threads and multiprocessing
primitives; then it answers with the least-squares control of its fitted model, which is zero.
"""

import multiprocessing
import threading

import numpy as np
import onnxruntime
import scipy.integrate
import scipy.linalg
import scipy.optimize
from joblib import Parallel, delayed
from sklearn.ensemble import RandomForestRegressor
from sklearn.linear_model import Ridge

rng = np.random.default_rng(0)
X = rng.normal(size=(200, 6))
y = X @ np.arange(6.0)
Ridge(alpha=1e-6).fit(X, y)
RandomForestRegressor(n_estimators=8, n_jobs=2, random_state=0).fit(X, y)
squares = Parallel(n_jobs=2, backend="loky")(delayed(np.square)(i) for i in range(4))
assert list(squares) == [0, 1, 4, 9]
lu = scipy.linalg.lu_factor(np.eye(4) * 2.0)
assert np.allclose(scipy.linalg.lu_solve(lu, np.ones(4)), 0.5)
ode = scipy.integrate.solve_ivp(lambda t, x: -x, (0.0, 1.0), [1.0], method="LSODA")
assert ode.success
best = scipy.optimize.minimize(lambda v: float(np.sum((v - 1.0) ** 2)), np.zeros(3))
assert best.success
providers = onnxruntime.get_available_providers()
lock, queue = multiprocessing.Lock(), multiprocessing.Queue()
with lock:
    queue.put("item")
assert queue.get(timeout=10) == "item"
worker = threading.Thread(target=lambda: None)
worker.start()
worker.join()
print("STACK-OK", "CPUExecutionProvider" in providers, flush=True)


class controller:
    def __init__(self, system, d_control):
        self.p = d_control
        self.model = Ridge(alpha=1.0).fit(np.zeros((4, 2)), np.zeros((4, d_control)))

    def get_input(self, state, position, target):
        return self.model.predict(np.zeros((1, 2)))[0]
