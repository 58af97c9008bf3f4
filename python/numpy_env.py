"""The AeroCharge step written in plain NumPy, for the speed comparison of
python/bench.py: what a researcher porting docs/model.md would write.

The defaults' model (ideal motion, expected channel, per-slot fairness, the
running-ratio reward, the paper's observation), vectorised over the BLSs,
in float64. The Bernoulli arrivals draw from NumPy's generator, so only the
deterministic `full-buffer` traffic can be compared with the Rust core
number for number (python/tests/test_numpy_port.py does).
"""

import math

import numpy as np


class NumpyEnv:
    def __init__(self, sensors, traffic="bernoulli", seed=0):
        self.w = self.h = 400.0
        self.z = 50.0
        self.start = np.array([100.0, 100.0])
        self.sensors = np.asarray(sensors, float)
        self.n = len(self.sensors)
        self.T = 200
        self.max_step = 20.0
        self.p_min_w, self.p_max_w = 1.0, 10.0
        lam = 3e8 / 915e6
        self.beta0_db = 10 * math.log10(lam**2 / (4 * math.pi) ** 2)
        self.alpha = 2.6
        self.d_max2 = 72.0**2
        self.tau, self.t_d = 0.5, 1.0
        self.split_db = 10 * math.log10(self.tau / (1 - self.tau))
        self.los_a, self.los_b, self.kappa = 4.88, 0.43, 0.2
        self.sub_hz = 1e6 / self.n
        self.noise_dbm = -110.0
        self.r_th = 1e3
        self.q_max = 20e3
        self.p_req, self.req_mean, self.req_std = 0.1, 2e3, 0.5e3
        self.traffic = traffic
        self.rng = np.random.default_rng(seed)
        self.obs = np.zeros(2 + 2 * self.n, np.float32)
        self.obs[2::2] = self.sensors[:, 0] / self.w
        self.obs[3::2] = self.sensors[:, 1] / self.h

    def propulsion_w(self, v):
        # Eq. 10 (Zeng, Xu and Zhang 2019)
        p0, pi, u_tip, v0 = 79.86, 88.63, 120.0, 4.03
        d0, rho, s, a = 0.6, 1.225, 0.05, 0.503
        return (
            p0 * (1 + 3 * v * v / u_tip**2)
            + pi * math.sqrt(math.sqrt(1 + v**4 / (4 * v0**4)) - v * v / (2 * v0**2))
            + 0.5 * d0 * rho * s * a * v**3
        )

    def reset(self):
        self.pos = self.start.copy()
        full = self.traffic == "full-buffer"
        self.backlog = np.full(self.n, self.q_max if full else 0.0)
        self.cum_fair = self.cum_energy = 0.0
        self.t = 0
        return self._observe()

    def _observe(self):
        self.obs[0] = self.pos[0] / self.w
        self.obs[1] = self.pos[1] / self.h
        return self.obs.copy()

    def step(self, u):
        u = np.clip(np.asarray(u, float), -1, 1)
        want = self.pos + self.max_step * u[:2]
        new = np.clip(want, 0, [self.w, self.h])
        border = bool(np.any(new != want))
        flown = new - self.pos
        self.pos = new
        p_u = self.p_min_w + 0.5 * (u[2] + 1) * (self.p_max_w - self.p_min_w)
        e = self.propulsion_w(math.hypot(*flown) / self.t_d) * self.t_d + p_u * self.tau * self.t_d
        if self.traffic == "bernoulli":
            req = self.rng.random(self.n) < self.p_req
            size = np.maximum(self.rng.normal(self.req_mean, self.req_std, self.n), 0.0) * req
            self.backlog = np.minimum(self.backlog + size, self.q_max)
        d2 = ((self.sensors - new) ** 2).sum(axis=1) + self.z**2
        inr = d2 <= self.d_max2
        pl_db = 5 * self.alpha * np.log10(d2)
        p_r = 10 * math.log10(p_u * 1e3) + self.beta0_db - pl_db
        x = np.minimum(p_r, 0.0)
        eta = np.clip(0.60 + x * (0.00625 - 1.875e-4 * x), 0, 1)
        p_h_dbm = 10 * np.log10(np.maximum(eta, 1e-30)) + x
        ok = inr & (p_r >= -40.0) & (eta > 0)
        theta = np.degrees(np.arcsin(self.z / np.sqrt(d2)))
        p_los = 1 / (1 + self.los_a * np.exp(-self.los_b * (theta - self.los_a)))
        fade = p_los + (1 - p_los) * self.kappa
        gain_db = self.beta0_db - pl_db + 10 * np.log10(fade)
        snr = 10 ** ((p_h_dbm + self.split_db + gain_db - self.noise_dbm) / 10)
        rate = self.sub_hz * np.log2(1 + snr)
        sent = np.where(ok & (rate >= self.r_th), np.minimum(self.backlog, rate * (1 - self.tau) * self.t_d), 0.0)
        if self.traffic == "bernoulli":
            self.backlog -= sent
        total = sent.sum()
        sq = (sent * sent).sum()
        j = total * total / (self.n * sq) if sq > 0 else 0.0
        self.cum_fair += total * j
        self.cum_energy += e
        reward = self.cum_fair / self.cum_energy - (1.0 if border else 0.0)
        self.t += 1
        return self._observe(), reward, False, self.t >= self.T, {}
