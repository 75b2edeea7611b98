import nop, numpy as np
from nop import _core
robot = nop.Robot.xarm6(); cfg = nop.Config()
r = nop.simulate(predictor="numerical", duration=3.0, noise_std=0.0)
N = 200
def P(x, hist):
    p, _ = _core.label_pair(robot, cfg.to_json(), x, hist, np.zeros((1, 18)))
    return np.asarray(p)
for k in [0, 1000, 2000]:
    x = r.x[k]
    hist = r.u_applied[k:k+N] if k + N <= len(r.t) else None
    # the delay line at step k holds the inputs applied at k..k+N-1
    p0 = P(x, hist)
    J = np.zeros((12, 12)); eps = 1e-6
    for i in range(12):
        d = np.zeros(12); d[i] = eps
        J[:, i] = (P(x + d, hist) - P(x - d, hist)) / (2 * eps)
    s = np.linalg.svd(J, compute_uv=False)
    print(f"t={k/1000:.1f}s  sigma*||J||_F = {0.005*np.linalg.norm(J):.4f}  (expected RMS |error| from noise)  largest singular value {s[0]:.1f}")
