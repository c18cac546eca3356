"""Realistic H1 estimates of the table's FRFs: noise sources and their statistics.

Noise sources (all uncorrelated with the recorded drive):
* floor motion along x, y and z, independent, displacement PSD
  S_g(f) = S0 / (1 + (f / f_g)^4) (flat below f_g, falling at 80 dB/decade above), rms
  `ground_rms_m` per axis; it reaches the sensor through the model's transmissibility;
* the external accelerometer's white noise, rms `sensor_noise_ms2` over 0-500 Hz,
  seen as displacement S_a / w^4 after the conditioner's integration;
* the power amplifiers' voltage noise, added to the drive after it is recorded, PSD
  `amplifier_noise_ratio` times the 1 V drive's PSD (so coherence falls at 0.3 V).

Frequency-domain estimate (`h1_from_spectra`): per frequency bin each of n_d Welch
segments gets independent circular Gaussian Fourier coefficients of drive and noise of
the PSDs above, Y_k = H (U_k + A_k) + sum_axis T_axis G_k + N_k, and
H1 = sum Y U* / sum |U|^2, coherence |sum Y U*|^2 / (sum |U|^2 sum |Y|^2). That is the
H1 estimator's exact sampling distribution for Gaussian signals and independent
segments (Bendat & Piersol ch. 9), without the leakage bias of a finite window.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["NoiseSpec", "ground_psd", "h1_from_spectra", "DRIVE_BAND_HZ", "MEASURED_BAND_HZ",
           "SENSOR_FS_HZ"]

# The random drive is flat on a band a little wider than the measured one, so the
# Welch window's leakage at the measured band's edges sees drive power on both sides.
DRIVE_BAND_HZ = (0.25, 110.0)
MEASURED_BAND_HZ = (0.5, 100.0)
SENSOR_FS_HZ = 1000.0
_QUARTIC_INTEGRAL = np.pi / (2 * np.sqrt(2))   # int_0^inf dx / (1 + x^4)


@dataclass(frozen=True)
class NoiseSpec:
    """Noise levels of a campaign (SI): see the module docstring."""

    ground_rms_m: float = 10e-6
    ground_corner_hz: float = 3.0
    sensor_noise_ms2: float = 5e-4
    amplifier_noise_ratio: float = 3e-3
    averages: int = 30

    def to_dict(self) -> dict:
        return dict(self.__dict__)


def ground_psd(f_hz: np.ndarray, noise: NoiseSpec) -> np.ndarray:
    """One-sided floor displacement PSD per axis (m^2/Hz)."""
    s0 = noise.ground_rms_m**2 / (noise.ground_corner_hz * _QUARTIC_INTEGRAL)
    return s0 / (1 + (np.asarray(f_hz) / noise.ground_corner_hz) ** 4)


def drive_psd(level_v: float) -> float:
    """One-sided PSD (V^2/Hz) of a flat random drive of rms level_v over the band."""
    return level_v**2 / (DRIVE_BAND_HZ[1] - DRIVE_BAND_HZ[0])


def sensor_psd(f_hz: np.ndarray, noise: NoiseSpec) -> np.ndarray:
    """Displacement PSD (m^2/Hz) of the accelerometer's white noise, integrated twice."""
    s_a = noise.sensor_noise_ms2**2 / (SENSOR_FS_HZ / 2)
    return s_a / (2 * np.pi * np.asarray(f_hz)) ** 4


def _cn(rng: np.random.Generator, shape, var) -> np.ndarray:
    """Circular complex Gaussian samples of variance var (broadcast over shape)."""
    sd = np.sqrt(np.asarray(var) / 2)
    return sd * (rng.standard_normal(shape) + 1j * rng.standard_normal(shape))


def h1_from_spectra(rng: np.random.Generator, f_hz: np.ndarray, H: np.ndarray,
                    transmissibility: list[np.ndarray], sensor_filter: np.ndarray,
                    level_v: float, noise: NoiseSpec) -> tuple[np.ndarray, np.ndarray]:
    """(H1, coherence) of one test: H the true FRF (m/V), transmissibility the
    sensor's reading per metre of floor motion along x, y, z, sensor_filter the
    conditioner's S(s) (applied to the accelerometer's own noise too)."""
    nd, nf = noise.averages, len(f_hz)
    shape = (nd, nf)
    s_uu = drive_psd(level_v)
    U = _cn(rng, shape, s_uu)
    A = _cn(rng, shape, noise.amplifier_noise_ratio * drive_psd(1.0))
    Y = H[None] * (U + A)
    s_g = ground_psd(f_hz, noise)
    for T in transmissibility:
        Y = Y + T[None] * _cn(rng, shape, s_g[None])
    Y = Y + sensor_filter[None] * _cn(rng, shape, sensor_psd(f_hz, noise)[None])
    s_yu = np.sum(Y * np.conj(U), axis=0)
    s_u = np.sum(np.abs(U) ** 2, axis=0)
    s_y = np.sum(np.abs(Y) ** 2, axis=0)
    return s_yu / s_u, np.abs(s_yu) ** 2 / (s_u * s_y)
