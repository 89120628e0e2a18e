"""The simulated cell's light and the camera's exposure and white balance.

A camera sees a surface of reflectance ``rho_c`` (per colour channel c) under a light of
spectrum ``E`` as ``exposure x wb_c x E_c x rho_c``. With three channels this is a
diagonal (von Kries) model: every effect of the light's colour, the camera's white
balance and its exposure is one gain per channel, applied to the rendered frame before
the sensor noise and the 8-bit clipping (:meth:`Light.gains`).

* The light's colour is a black-body colour temperature (K). Its channel weights are
  Planck's law at one representative wavelength per channel (blue 465 nm, green 540 nm,
  red 610 nm), relative to the neutral light :data:`NEUTRAL_K` (5500 K, the light the
  scene's colours are defined under).
* The camera's white balance is the temperature it corrects for: a setting of T K
  divides by the weights of a T K light, so a camera set to the light's temperature
  renders it neutral; set to 3200 K under daylight, the frame turns blue. Or explicit
  per-channel gains (B, G, R).
* The white-balance gains of a temperature setting are normalised so that the
  strongest is 1: white balance never pushes a channel past the sensor's range (a
  strong setting darkens the frame instead); exposure is separate and does clip.
  Explicit gains are used as given.
* Auto white balance (``awb_drift`` > 0) hunts slowly around neutral: the red and blue
  gains wander by up to ``awb_drift`` (a fraction) with periods of about
  ``awb_period_s``, as a webcam's AWB does between two times of day.

Qt-free; used by :mod:`services.sim.render` and the camera server.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["Light", "LightError", "NEUTRAL_K", "temperature_weights"]

#: The light the scene's colours are defined under; a camera balanced for it is neutral.
NEUTRAL_K = 5500.0
_K_RANGE = (1500.0, 15000.0)
_WAVELENGTH_NM = np.array([465.0, 540.0, 610.0])  # B, G, R
_C2 = 1.4388e7  # second radiation constant h c / k, nm K


class LightError(ValueError):
    """A light setting out of range; the message names what arrived."""


def temperature_weights(kelvin: float) -> np.ndarray:
    """(3,) float64 B, G, R weights of a black-body light of ``kelvin`` relative to
    :data:`NEUTRAL_K`, green = 1 (Planck's law at one wavelength per channel)."""
    def planck(t: float) -> np.ndarray:
        lam = _WAVELENGTH_NM
        return 1.0 / (lam ** 5 * (np.exp(_C2 / (lam * t)) - 1.0))

    w = planck(float(kelvin)) / planck(NEUTRAL_K)
    return w / w[1]


def _check(name: str, v, lo: float, hi: float, *, optional: bool = False):
    if v is None and optional:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
            or not lo <= v <= hi:
        raise LightError(f"{name} must be a number in [{lo:g}, {hi:g}], got {v!r}")
    return float(v)


@dataclass(frozen=True)
class Light:
    """Exposure, light colour and white balance of the simulated camera.

    Attributes
    ----------
    exposure : float
        Exposure gain, 0.1-4 (1 = the scene as defined).
    light_k : float
        Colour temperature of the light, K.
    white_balance_k : float or None
        The camera's white-balance setting, K; None = balanced for ``light_k``.
    gains : (float, float, float) or None
        Explicit white-balance gains (B, G, R), each 0.2-5; override ``white_balance_k``.
    awb_drift : float
        Auto white balance: largest excursion of the red and blue gains, a fraction
        0-0.5 (0 = off).
    awb_period_s : float
        Period of the slowest AWB wander, seconds.
    """

    exposure: float = 1.0
    light_k: float = NEUTRAL_K
    white_balance_k: float | None = None
    gains: tuple[float, float, float] | None = None
    awb_drift: float = 0.0
    awb_period_s: float = 120.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "exposure", _check("exposure", self.exposure, 0.1, 4.0))
        object.__setattr__(self, "light_k", _check("light_k", self.light_k, *_K_RANGE))
        object.__setattr__(self, "white_balance_k", _check(
            "white_balance_k", self.white_balance_k, *_K_RANGE, optional=True))
        object.__setattr__(self, "awb_drift", _check("awb_drift", self.awb_drift, 0.0, 0.5))
        object.__setattr__(self, "awb_period_s",
                           _check("awb_period_s", self.awb_period_s, 1.0, 3600.0))
        if self.gains is not None:
            try:
                g = tuple(float(v) for v in self.gains)
            except (TypeError, ValueError):
                raise LightError(f"gains must be three numbers (B, G, R), got "
                                 f"{self.gains!r}") from None
            if len(g) != 3:
                raise LightError(f"gains must be three numbers (B, G, R), got {self.gains!r}")
            for name, v in zip("BGR", g, strict=True):
                _check(f"gain {name}", v, 0.2, 5.0)
            object.__setattr__(self, "gains", g)

    @property
    def neutral(self) -> bool:
        return self.gains_at(0.0).tolist() == [1.0, 1.0, 1.0] and self.awb_drift == 0

    def white_balance(self) -> np.ndarray:
        """(3,) B, G, R gains of the light's colour and the camera's white balance
        (without exposure and AWB): explicit gains as given, a temperature's with the
        strongest gain 1."""
        if self.gains is not None:
            return np.asarray(self.gains, dtype=np.float64)
        wb = self.light_k if self.white_balance_k is None else self.white_balance_k
        g = temperature_weights(self.light_k) / temperature_weights(wb)
        return g / g.max()

    def awb(self, t_s: float) -> np.ndarray:
        """(3,) the auto white balance's gains at time ``t_s`` (all 1 when it is off).

        Two incommensurate sinusoids per channel (periods P and 0.63 P) move the red and
        blue gains in opposite directions mostly, as a colour temperature would, with a
        smaller independent part; the result is normalised to mean 1."""
        if self.awb_drift <= 0:
            return np.ones(3)
        p = self.awb_period_s
        w = 2.0 * math.pi * float(t_s)
        temp = 0.75 * math.sin(w / p + 0.4) + 0.25 * math.sin(w / (0.63 * p) + 2.1)
        tint = 0.5 * math.sin(w / (0.81 * p) + 4.0)
        a = self.awb_drift
        g = np.array([1.0 + a * (temp + 0.3 * tint) / 1.15, 1.0 - a * 0.3 * tint / 1.15,
                      1.0 - a * temp / 1.15])
        return g / g.mean()

    def gains_at(self, t_s: float) -> np.ndarray:
        """(3,) float64: every gain the frame gets at time ``t_s`` (B, G, R)."""
        return self.exposure * self.white_balance() * self.awb(t_s)

    def with_changes(self, **changes) -> Light:
        """A copy with some fields changed (validated); unknown names raise LightError."""
        fields = asdict(self)
        unknown = sorted(set(changes) - set(fields))
        if unknown:
            raise LightError(f"unknown light settings {unknown}; known: {sorted(fields)}")
        fields.update(changes)
        return Light(**fields)

    def to_dict(self, t_s: float | None = None) -> dict:
        d = asdict(self)
        d["gains"] = None if self.gains is None else list(self.gains)
        if t_s is not None:
            d["channel_gains_bgr"] = [round(float(v), 4) for v in self.gains_at(t_s)]
        return d
