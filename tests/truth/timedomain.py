"""Time-domain simulation of the truth model with nonlinear contacts, and Welch H1.

Integrator: the linear part is stepped exactly (matrix exponential) for a force that is
linear in time over each sub-step h (first-order hold of the drive and the floor
motion); the nonlinear forces (friction, hardening) are held over the sub-step at
their value from the state at its start. With h = 0.25 ms and the drive band below
100 Hz the first-order hold's only error is its known transfer sinc^2(f h) (0.2 % at
100 Hz), which the H1 divides out.

Explicit held friction is stable when h (F_c / v_s) lambda_max < 2, lambda_max the
largest eigenvalue of J M^-1 J^T over the contacts (the inverse effective mass); the
regularisation velocity used is raised to max(v_s, 2 h F_c lambda_max), i.e. to a
quarter of the stability limit, and reported.

Several tests are simulated at once (a batch: one column per test), so a 15-test
campaign costs one loop over sub-steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm
from scipy.signal import csd, welch

from .measurement import DRIVE_BAND_HZ, MEASURED_BAND_HZ, NoiseSpec, drive_psd, ground_psd, sensor_psd
from .table import ACTUATORS

__all__ = ["TimeDomainSpec", "TimeTest", "simulate", "welch_h1", "foh_discretise",
           "band_limited_noise"]


@dataclass(frozen=True)
class TimeDomainSpec:
    """Sub-step (s), recorded sample rate (Hz), settling time dropped (s), recorded
    length (s), Welch segment (s) and overlap."""

    substep_s: float = 2.5e-4
    sample_rate_hz: float = 1000.0
    settle_s: float = 2.0
    record_s: float = 60.0
    segment_s: float = 4.0
    overlap: float = 0.5

    def to_dict(self) -> dict:
        return dict(self.__dict__)


@dataclass(frozen=True)
class TimeTest:
    """One test: drive weights, external-sensor point and axis, drive rms (V)."""

    drive: dict
    point: str
    direction: str
    level_v: float


def foh_discretise(A: np.ndarray, B: np.ndarray, h: float):
    """(Phi, Gamma1, Gamma2): x(h) = Phi x0 + Gamma1 u0 + Gamma2 (u1 - u0) for u
    linear over [0, h] (Gamma1 alone is the zero-order hold)."""
    nx, nu = B.shape
    Z = np.zeros((nx + 2 * nu, nx + 2 * nu))
    Z[:nx, :nx] = A * h
    Z[:nx, nx:nx + nu] = B * h
    Z[nx:nx + nu, nx + nu:] = np.eye(nu)
    E = expm(Z)
    return E[:nx, :nx], E[:nx, nx:nx + nu], E[:nx, nx + nu:]


def band_limited_noise(rng: np.random.Generator, n: int, fs: float, psd, shape=()) -> np.ndarray:
    """Gaussian noise, last axis of length n at fs, with one-sided PSD psd(f) (a
    callable of the rfft frequencies), by random spectral amplitudes and phases."""
    f = np.fft.rfftfreq(n, 1 / fs)
    amp = np.sqrt(np.asarray(psd(f)) * fs * n / 2)   # |X_k| for a one-sided PSD
    X = amp * (rng.standard_normal(shape + f.shape) + 1j * rng.standard_normal(shape + f.shape)) / np.sqrt(2)
    X[..., 0] = 0.0
    return np.fft.irfft(X, n)


def _band_psd(level_v: float):
    lo, hi = DRIVE_BAND_HZ
    return lambda f: np.where((f >= lo) & (f <= hi), drive_psd(level_v), 0.0)


def simulate(model, tests: list[TimeTest], spec: TimeDomainSpec, noise: NoiseSpec,
             rng: np.random.Generator, progress=None):
    """Simulate every test (a batch); returns (u, y, info): recorded drive (V) and
    external sensor displacement (m), each n_tests x n_samples at
    spec.sample_rate_hz with the settling time dropped, and info (the regularisation
    velocity used, the number of sub-steps)."""
    asm, n = model.assembly, model.assembly.n
    s_probe = np.array([2j * np.pi * 10.0])
    if np.any(asm.L) or not np.allclose(model.drive_filter(s_probe), 1) \
            or not np.allclose(model.sensor_filter(s_probe), 1):
        raise ValueError("the time-domain simulation takes mechanical effects only "
                         "(no loss factor, drive or sensor filter)")
    h = spec.substep_s
    ratio = int(round(1 / (spec.sample_rate_hz * h)))
    fs_sub = 1 / h
    n_rec = int(round((spec.settle_s + spec.record_s) * spec.sample_rate_hz))
    n_sub = n_rec * ratio
    T = len(tests)

    Minv = np.linalg.inv(asm.M)
    K, C = asm.K[:n, :n], asm.C[:n, :n]
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-Minv @ K, -Minv @ C]])
    Bf = np.vstack([np.zeros((n, n)), Minv])
    Phi, G1, G2 = foh_discretise(A, Bf, h)

    W = np.array([[t.drive.get(a, 0.0) for a in ACTUATORS] for t in tests]).T   # 8 x T
    Bw = asm.B[:n] @ W                                                           # n x T
    Kg, Cg = asm.K[:n, n:n + 3], asm.C[:n, n:n + 3]   # floor translations only
    c = np.array([model.sensor_vector(t.point, t.direction)[:n] for t in tests])  # T x n

    # Signals. Drive and amplifier noise at the sub-step rate (the drive's shape
    # matters to 0.2 %), floor motion at the recorded rate, interpolated.
    u = np.stack([band_limited_noise(rng, n_sub, fs_sub, _band_psd(t.level_v)) for t in tests])
    u *= np.array([t.level_v for t in tests])[:, None] / np.std(u, axis=1, keepdims=True)
    amp = band_limited_noise(rng, n_sub, fs_sub,
                             _band_psd(np.sqrt(noise.amplifier_noise_ratio)), (T,))
    act = u + amp
    fs = spec.sample_rate_hz
    g = band_limited_noise(rng, n_rec, fs, lambda f: ground_psd(np.maximum(f, 1e-3), noise), (T, 3))
    fg = np.fft.rfftfreq(n_rec, 1 / fs)
    gd = np.fft.irfft(np.fft.rfft(g) * (2j * np.pi * fg), n_rec)
    t_rec = np.arange(n_rec) / fs

    contacts, hard = asm.contacts, asm.hardening
    nc = len(contacts)
    if nc:
        Jq = np.zeros((nc, 3, n))
        Jg = np.zeros((nc, 3, 3))
        for i, ct in enumerate(contacts):
            k = ct.J.shape[0]
            Jq[i, :k] = ct.J[:, :n]
            Jg[i, :k] = ct.J[:, n:n + 3]
        Jq2, Jg2 = Jq.reshape(3 * nc, n), Jg.reshape(3 * nc, 3)
        lam = np.linalg.eigvalsh(Jq2 @ Minv @ Jq2.T).max()
        fc = np.array([ct.force_n for ct in contacts])
        vs = np.maximum(np.array([ct.v_s for ct in contacts]), 2 * h * fc.max() * lam)
        GJ = G1 @ Jq2.T
    if hard:
        Hq = np.vstack([hd.J[:, :n] for hd in hard])
        Hg = np.vstack([hd.J[:, n:n + 3] for hd in hard])
        k3 = np.array([hd.k3 for hd in hard])[:, None]
        GH = G1 @ Hq.T
    info = {"regularisation_v_s": float(vs.max()) if nc else None, "substeps": n_sub}

    x = np.zeros((2 * n, T))
    y = np.zeros((T, n_rec))
    chunk = 4000
    for k0 in range(0, n_sub, chunk):
        k1 = min(k0 + chunk, n_sub)
        ks = np.arange(k0, k1 + 1)
        ts = ks * h
        a = act[:, np.minimum(ks, n_sub - 1)]                              # T x K
        gi = np.stack([[np.interp(ts, t_rec, g[i, j]) for j in range(3)] for i in range(T)])
        gdi = np.stack([[np.interp(ts, t_rec, gd[i, j]) for j in range(3)] for i in range(T)])
        F = Bw[:, :, None] * a[None] - np.einsum("nj,tjk->ntk", Kg, gi) \
            - np.einsum("nj,tjk->ntk", Cg, gdi)                             # n x T x K
        lin = np.einsum("ab,btk->atk", G1 - G2, F[..., :-1]) + np.einsum("ab,btk->atk", G2, F[..., 1:])
        for j, k in enumerate(range(k0, k1)):
            if k % ratio == 0:
                y[:, k // ratio] = np.einsum("tn,nt->t", c, x[:n])
            xn = Phi @ x + lin[:, :, j]
            if nc:
                v = (Jq2 @ x[n:] + Jg2 @ gdi[:, :, j].T).reshape(nc, 3, T)
                speed = np.sqrt(np.einsum("ckt,ckt->ct", v, v))
                scale = -fc[:, None] * np.tanh(speed / vs[:, None]) / np.maximum(speed, 1e-30)
                xn += GJ @ (v * scale[:, None, :]).reshape(3 * nc, T)
            if hard:
                dz = Hq @ x[:n] + Hg @ gi[:, :, j].T
                xn += GH @ (-k3 * dz**3)
            x = xn
        if progress is not None:
            progress(k1 / n_sub)
    y += band_limited_noise(rng, n_rec, fs,
                            lambda f: np.where(f > 0.2, sensor_psd(np.maximum(f, 0.2), noise), 0.0),
                            (T,))
    keep = int(round(spec.settle_s * fs))
    return u[:, ::ratio][:, keep:], y[:, keep:], info


def welch_h1(u: np.ndarray, y: np.ndarray, spec: TimeDomainSpec, band=MEASURED_BAND_HZ):
    """(f, H1, coherence, segments) by Welch averaging (Hann, spec's segment and
    overlap), kept on band, with the first-order hold's sinc^2(f h) divided out."""
    fs = spec.sample_rate_hz
    nper = int(round(spec.segment_s * fs))
    nover = int(round(spec.overlap * nper))
    f, s_uy = csd(u, y, fs=fs, window="hann", nperseg=nper, noverlap=nover)
    _, s_uu = welch(u, fs=fs, window="hann", nperseg=nper, noverlap=nover)
    _, s_yy = welch(y, fs=fs, window="hann", nperseg=nper, noverlap=nover)
    keep = (f >= band[0] - 1e-9) & (f <= band[1] + 1e-9)
    hold = np.sinc(f * spec.substep_s) ** 2
    H = s_uy / s_uu / hold
    coh = np.abs(s_uy) ** 2 / (s_uu * s_yy)
    segments = (u.shape[-1] - nper) // (nper - nover) + 1
    return f[keep], H[..., keep], np.clip(coh[..., keep], 0, 1), segments
