"""Instrument models of the chapter 6 experiments: pressure depth, camera x, serial-link delay.

Each instrument turns the true position sampled at its own rate into what the controller
receives: held between its samples (zero-order hold), quantised to its resolution, with seeded
Gaussian noise (any generator with numpy's ``normal(loc, scale, size)``; the experiments use
:class:`modelgen.model.noise.NoiseStream`, which their generated C reproduces bit for bit). The
numbers and their sources are in docs/thrusters.md ("Instruments"); the defaults:

* depth (section 6.1: MS5803-14BA pressure sensor): output steps of 0.1 mbar, RMS resolution
  0.2 mbar at OSR 4096 (the datasheet's table), read as noise of standard deviation 0.2 mbar;
  with fresh water, 1 mbar = 100 Pa / (rho g) = 100 / (1000 * 9.81) m = 10.2 mm of depth.
* x (section 6.6: a camera in front of the tank, the centroid of a red area): 30 frames/s, the
  180 cm tank imaged over 640 pixels (a VGA webcam: an assumption, the thesis names no camera),
  the centroid quantised to a pixel and jittering by 0.5 pixel (standard deviation).
* the serial link of the Simulink-in-the-loop set-up (section 6.2: sensor frame to MATLAB,
  PWM frame back): an assumed 2-sample round trip at the 50 Hz loop, see :class:`LinkDelay`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Instrument", "LinkDelay", "pressure_depth", "camera_x", "MBAR_DEPTH_M"]

#: Depth (m) of 1 mbar of fresh water (rho = 1000 kg/m^3, g = 9.81 m/s^2).
MBAR_DEPTH_M = 100.0 / (1000.0 * 9.81)


@dataclass(frozen=True)
class Instrument:
    """A sampled, quantised, noisy measurement of one position."""

    name: str
    rate_hz: float
    quantum: float  # m: the output step
    noise_std: float  # m
    source: str = ""

    def sample_times(self, horizon: float) -> np.ndarray:
        """The instrument's sample instants in [0, horizon]."""
        n = int(math.floor(horizon * self.rate_hz + 1e-9))
        return np.arange(n + 1) / self.rate_hz

    def measure(self, true: np.ndarray, rng) -> np.ndarray:
        """Quantised noisy readings of the true positions ``true`` (one per sample): ``true +
        rng.normal(0, noise_std)`` rounded to the step, half to even (numpy's round, C's
        ``rint``); ``rng`` a :class:`numpy.random.Generator` or a
        :class:`~modelgen.model.noise.NoiseStream`."""
        noisy = np.asarray(true, dtype=float) + rng.normal(0.0, self.noise_std, np.shape(true))
        return np.round(noisy / self.quantum) * self.quantum

    @property
    def resolution(self) -> float:
        """The smallest meaningful change: the larger of the step and the noise level (it
        sets the STA's sigmoid slope b, :func:`modelgen.controllers.sta.sigmoid_slope`)."""
        return max(self.quantum, self.noise_std)


def pressure_depth(osr_rms_mbar: float = 0.2, step_mbar: float = 0.1) -> Instrument:
    """Depth from the MS5803-14BA at OSR 4096 (module docstring); sampled at the loop rate
    (its 9.04 ms conversion is shorter than the 20 ms loop)."""
    return Instrument(
        "depth (MS5803-14BA)",
        rate_hz=50.0,
        quantum=step_mbar * MBAR_DEPTH_M,
        noise_std=osr_rms_mbar * MBAR_DEPTH_M,
        source="MS5803-14BA datasheet: 0.1 mbar output step, 0.2 mbar RMS at OSR 4096",
    )


def camera_x(
    frame_rate: float = 30.0, span_m: float = 1.80, pixels: int = 640, jitter_px: float = 0.5
) -> Instrument:
    """x from the tank camera: ``span_m`` imaged over ``pixels`` (module docstring)."""
    px = span_m / pixels
    return Instrument(
        "x (camera)",
        rate_hz=frame_rate,
        quantum=px,
        noise_std=jitter_px * px,
        source=f"{span_m * 100:g} cm over {pixels} px at {frame_rate:g} frames/s (assumed camera)",
    )


@dataclass(frozen=True)
class LinkDelay:
    """The Simulink-in-the-loop round trip in whole loop samples: a measurement taken at sample
    k reaches the thrusters' command at sample k + ``samples`` (section 6.2: serial to
    Ethernet to power line and back; assumed, docs/thrusters.md)."""

    samples: int = 2

    def seconds(self, dt: float) -> float:
        """The delay in seconds at loop period ``dt``."""
        return self.samples * dt
