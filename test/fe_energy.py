"""Independent finite-element check of elastic stability (tests only; numpy, no model code).

Unloaded, the equilibrium twist of the tubes minimises the elastic energy in the *absolute*
material angles psi_i(s) of the tubes (psi_i(0) = theta_i, tube i on [0, l_i])::

    E = sum_i int_0^{l_i} K33_i / 2 (psi_i' - u_hat_i,z)^2 ds + int_0^{l_1} V(psi(s)) ds,
    V = -(1 / (2 sum K11)) |sum_i K11_i R_z(psi_i) u_hat_i,xy|^2     (tubes present at s),

the bending energy minimised over the common curvature u_xy of eq. (5) (up to a constant). This
is a different formulation from the model's (no relative angles, no moments beta, no elimination
of tube 1's twist). Discretised with piecewise linear psi_i on a grid with nodes on every segment
boundary and the trapezoidal rule for V, an equilibrium is a root of grad E_h and is stable iff
the Hessian of E_h (psi_i(0) fixed) is positive definite.
"""

from __future__ import annotations

import numpy as np


class FiniteElementEnergy:
    """E_h of the module docstring for one robot and controls y = [L, theta] (SI)."""

    def __init__(self, robot, y, elements_per_metre: float = 1000.0):
        n = robot.n_tubes
        self.n = n
        self.K11 = np.array([t.K11 for t in robot.tubes])
        self.K33 = np.array([t.K33 for t in robot.tubes])
        self.uxy = np.array([t.precurvature[:2] for t in robot.tubes], float)
        self.uz = np.array([t.precurvature[2] for t in robot.tubes], float)
        L, self.theta = np.asarray(y[:n], float), np.asarray(y[n:], float)
        nodes, present = [0.0], []          # present[e]: number of tubes in element e
        for k in range(n, 0, -1):
            m = max(int(np.ceil(L[k - 1] * elements_per_metre)), 1) if L[k - 1] > 0 else 0
            nodes += list(nodes[-1] + L[k - 1] * np.arange(1, m + 1) / m)
            present += [k] * m
        self.s, self.present = np.array(nodes), np.array(present)
        self.h = np.diff(self.s)
        # tube i has nodes 0..last[i]; unknowns: its nodes 1..last[i]
        self.last = [int(np.sum(self.present > i)) for i in range(n)]
        self.offset = np.concatenate([[0], np.cumsum(self.last)])
        self.size = int(self.offset[-1])

    def angles(self, u) -> list[np.ndarray]:
        """psi_i at its nodes 0..last[i] from the unknowns u."""
        return [np.concatenate([[self.theta[i]], u[self.offset[i]:self.offset[i + 1]]])
                for i in range(self.n)]

    def _node_weights(self):
        """Trapezoid weight of every (node, tube count) pair: w[j, k - 1] for nodes j."""
        w = np.zeros((self.s.size, self.n))
        for e, k in enumerate(self.present):
            w[e, k - 1] += self.h[e] / 2
            w[e + 1, k - 1] += self.h[e] / 2
        return w

    def _potential_derivatives(self, psi):
        """Gradient (k) and Hessian (k x k) of V at one node for the k tubes present."""
        k = psi.size
        K, ksum = self.K11[:k], self.K11[:k].sum()
        c, s = np.cos(psi), np.sin(psi)
        a = np.stack([c * self.uxy[:k, 0] - s * self.uxy[:k, 1],
                      s * self.uxy[:k, 0] + c * self.uxy[:k, 1]], axis=1)
        Ja = np.stack([-a[:, 1], a[:, 0]], axis=1)
        S = K @ a
        grad = -K * (Ja @ S) / ksum
        hess = -np.outer(K, K) * (a @ a.T) / ksum + np.diag(K * (a @ S)) / ksum
        return grad, hess

    def gradient_and_hessian(self, u):
        """grad E_h (size) and its Hessian (size x size) at the unknowns u."""
        psi = self.angles(u)
        full = self.size + self.n                      # with the fixed base nodes
        index = [np.concatenate([[self.size + i], self.offset[i] + np.arange(self.last[i])])
                 for i in range(self.n)]
        g, H = np.zeros(full), np.zeros((full, full))
        for i in range(self.n):                        # torsion: linear elements
            idx, h = index[i], self.h[:self.last[i]]
            slope = np.diff(psi[i]) / h - self.uz[i]
            ge = self.K33[i] * slope
            np.add.at(g, idx[1:], ge)
            np.add.at(g, idx[:-1], -ge)
            kh = self.K33[i] / h
            for a, b, sign in ((1, 1, 1), (0, 0, 1), (0, 1, -1), (1, 0, -1)):
                np.add.at(H, (idx[a:a + h.size], idx[b:b + h.size]), sign * kh)
        w = self._node_weights()
        for j in range(self.s.size):
            for k in range(1, self.n + 1):
                if w[j, k - 1] == 0:
                    continue
                idx = [index[i][j] for i in range(k)]
                gv, hv = self._potential_derivatives(np.array([psi[i][j] for i in range(k)]))
                g[idx] += w[j, k - 1] * gv
                H[np.ix_(idx, idx)] += w[j, k - 1] * hv
        return g[:self.size], H[:self.size, :self.size]

    def equilibrium(self, u0, tol: float = 1e-13, max_iter: int = 50):
        """Newton on grad E_h = 0 from u0; returns the unknowns (raises if not converged)."""
        u = np.array(u0, float)
        for _ in range(max_iter):
            g, H = self.gradient_and_hessian(u)
            if np.abs(g).max() < tol:
                return u
            u -= np.linalg.solve(H, g)
        raise RuntimeError(f"FE Newton did not converge, |grad| = {np.abs(g).max():.3g}")

    def unknowns_from_relative(self, s, alpha, psi1):
        """Unknowns from the relative angles alpha_i = psi_i - psi_1 (i >= 2) and psi_1 given at
        arclengths s (interpolated linearly onto the grid)."""
        p1 = np.interp(self.s, s, psi1)
        parts = [p1[1:self.last[0] + 1]]
        for i in range(1, self.n):
            parts.append((p1 + np.interp(self.s, s, alpha[:, i - 1]))[1:self.last[i] + 1])
        return np.concatenate(parts)

    def relative_angles_at_base_end(self, u):
        """psi_i - psi_1 at the end l_i of each tube i >= 2 (to tell equilibria apart)."""
        psi = self.angles(u)
        return np.array([psi[i][-1] - psi[0][self.last[i]] for i in range(1, self.n)])
