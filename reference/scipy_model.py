"""An independent implementation of docs/model.md in numpy/scipy.

Written from the spec alone (it shares no code with the Rust library): the
state is [x_2..x_N, v_2..v_N] (positions first, not interleaved), the
integration is scipy's solve_ivp and the peak is located by scipy's own
event machinery. Used by the comparison tests and by the benchmarks as
"what a researcher would write in Python".

SI units; shortening is a negative strain rate.
"""

from __future__ import annotations

import dataclasses
import numpy as np
from scipy.integrate import solve_ivp
from scipy.sparse import lil_matrix

FIBRES = {"slow": (-5.0, 0.18), "fast": (-10.0, 0.29)}
BASE = dict(L0=0.034, A=29e-6, rho=1060.0, sigma0=200e3)
W, R, S = 0.6, 2.3, 0.3
C1, C2 = -13.816, 9.210


@dataclasses.dataclass
class Muscle:
    fibre: str = "fast"
    activation: float = 1.0
    scale: float = 1.0
    masses: int = 16
    load: float = 0.01

    def __post_init__(self):
        lam = self.scale
        self.L0 = BASE["L0"] * lam
        area = BASE["A"] * lam**2
        self.M = BASE["rho"] * area * self.L0
        self.F0 = BASE["sigma0"] * area
        self.m = self.M / self.masses
        self.l0 = self.L0 / (self.masses - 1)
        self.e0, self.k = FIBRES[self.fibre]
        self.Fe = self.load * self.F0


def fa(eps):
    return np.exp(-np.abs(((eps + 1.0) ** W - 1.0) / S) ** R)


def fv(rate, e0, k):
    x = rate / e0
    short = (1.0 - x) / (1.0 + x / k)
    lengthen = 1.5 - 0.5 * (1.0 + x) / (1.0 - 7.56 * x / k)
    return np.where(rate < 0.0, short, lengthen)


def fp(eps):
    return np.exp(C1 + C2 * (eps + 1.0))


def make_rhs(mu: Muscle):
    K = mu.masses - 1

    def forces(y):
        x = np.concatenate(([0.0], y[:K]))
        v = np.concatenate(([0.0], y[K:]))
        eps = np.diff(x) / mu.l0 - 1.0
        rate = np.diff(v) / mu.l0
        return mu.F0 * (mu.activation * fa(eps) * fv(rate, mu.e0, mu.k) + fp(eps))

    def rhs(t, y):
        F = forces(y)
        right = np.append(F[1:], mu.Fe)  # force pulling each moving mass to +x
        acc = (right - F) / mu.m
        return np.concatenate((y[K:], acc))

    return rhs, forces


def sparsity(K):
    pat = lil_matrix((2 * K, 2 * K))
    for j in range(K):
        pat[j, K + j] = 1
        for i in range(max(0, j - 1), min(K, j + 2)):
            pat[K + j, i] = 1
            pat[K + j, K + i] = 1
    return pat.tocsr()


def isotonic(mu: Muscle, prestretch=0.0, rtol=1e-11, atol=1e-13, method="Radau",
             strain_limit=-0.5, t_end=None, banded=True):
    """Simulation I (or II with a fixed prestretch). Returns a dict with the
    peak strain rate, its time and L/L0, and the solver's statistics."""
    K = mu.masses - 1
    rhs, forces = make_rhs(mu)
    x0 = mu.l0 * (1.0 + prestretch) * np.arange(1, K + 1)
    y0 = np.concatenate((x0, np.zeros(K)))
    atol_vec = np.concatenate((np.full(K, atol * mu.L0), np.full(K, atol * mu.L0 * abs(mu.e0))))

    def peak(t, y):
        return rhs(t, y)[-1]
    peak.direction = 1.0
    peak.terminal = t_end is None

    def strain(t, y):
        x = np.concatenate(([0.0], y[:K]))
        return np.min(np.diff(x) / mu.l0 - 1.0) - strain_limit
    strain.direction = -1.0
    strain.terminal = True

    kwargs = {}
    if banded and method in ("Radau", "BDF"):
        kwargs["jac_sparsity"] = sparsity(K)
    t_bound = t_end if t_end is not None else 100.0 / abs(mu.e0)
    sol = solve_ivp(rhs, (0.0, t_bound), y0, method=method, rtol=rtol, atol=atol_vec,
                    events=None if t_end is not None else [peak, strain], dense_output=True, **kwargs)
    if t_end is not None:
        return dict(y_end=sol.y[:, -1], t=sol.t, nfev=sol.nfev, steps=sol.t.size - 1)
    if sol.t_events[0].size:
        t_star = sol.t_events[0][0]
        y_star = sol.y_events[0][0]
        interior = True
    else:
        t_star = sol.t[-1]
        y_star = sol.y[:, -1]
        interior = False
    rate = y_star[-1] / mu.L0
    return dict(
        max_strain_rate=rate,
        max_strain_rate_ratio=rate / mu.e0,
        t_peak=t_star,
        length_at_peak=y_star[K - 1] / mu.L0,
        interior=interior,
        nfev=sol.nfev,
        steps=sol.t.size - 1,
    )


if __name__ == "__main__":
    import json
    import sys
    args = json.loads(sys.argv[1]) if len(sys.argv) > 1 else {}
    print(json.dumps({k: (bool(v) if isinstance(v, (bool, np.bool_)) else float(v))
                      for k, v in isotonic(Muscle(**args)).items()}))
