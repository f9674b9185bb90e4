"""Ground (base) motion generators: seeded, reproducible, with exact derivatives.

Each generator returns a :class:`GroundMotion` holding displacement, velocity and
acceleration sampled at the same instants. Random records are built in the frequency domain,
so the three signals are exact derivatives of each other and the record is periodic (the
plant wraps around at its end); sines and sweeps are analytic.

**Decision D2** (``docs/design.md``): the default excitation is band-limited random velocity,
0.5-100 Hz, flat spectrum, with its rms set exactly (30 um/s, the paper's "VC-C condition"
of the simulations). The paper's experiment saw 23.0 um/s (VC-C) and 321 um/s (VC-A).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from pneutdc_common.errors import ParameterError
from pneutdc_common.validation import as_nonnegative, as_positive
from pneutdc_plant.criteria import criterion, third_octave_bands

__all__ = [
    'GROUND_KINDS',
    'GroundMotion',
    'band_limited_random',
    'criterion_shaped',
    'random_signal',
    'from_config',
    'replay',
    'sine',
    'sweep',
]


@dataclass(frozen=True)
class GroundMotion:
    """Vertical base motion sampled at ``sample_rate``.

    Parameters
    ----------
    sample_rate : float
        [Hz].
    displacement, velocity, acceleration : numpy.ndarray
        Base motion [m, m/s, m/s^2], same length.
    periodic : bool
        True when the record repeats seamlessly (the plant then wraps around at its end);
        otherwise the plant holds the last sample.
    description : str
        Human-readable origin, recorded in ``summary.json``.
    """

    sample_rate: float
    displacement: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    periodic: bool = True
    description: str = ''
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.acceleration)
        if n < 4:
            raise ParameterError(f'a ground record needs at least 4 samples, got {n}')
        if not (len(self.velocity) == len(self.displacement) == n):
            raise ParameterError('ground displacement, velocity and acceleration differ in length')
        for name in ('displacement', 'velocity', 'acceleration'):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ParameterError(f'ground {name} contains NaN or inf')

    def __len__(self) -> int:
        return len(self.acceleration)

    @property
    def duration(self) -> float:
        """Record length [s]."""
        return len(self) / self.sample_rate

    def rms_velocity(self) -> float:
        """Rms of the velocity over the record [m/s]."""
        return float(np.sqrt(np.mean(self.velocity**2)))


def _check_record(duration: float, sample_rate: float) -> int:
    as_positive('duration', duration, 's')
    as_positive('sample_rate', sample_rate, 'Hz')
    n = int(round(duration * sample_rate))
    if n < 4:
        raise ParameterError(
            f'duration {duration} s at {sample_rate} Hz gives fewer than 4 samples'
        )
    return n


def _check_band(band: tuple[float, float], sample_rate: float) -> tuple[float, float]:
    lo, hi = float(band[0]), float(band[1])
    if not 0.0 <= lo < hi:
        raise ParameterError(f'frequency band must satisfy 0 <= low < high, got {band}')
    if hi > sample_rate / 2:
        raise ParameterError(
            f'upper band edge {hi} Hz is above the Nyquist frequency {sample_rate / 2} Hz'
        )
    return lo, hi


def _from_velocity_spectrum(
    spectrum: np.ndarray, n: int, sample_rate: float, **kwargs: Any
) -> GroundMotion:
    freq = np.fft.rfftfreq(n, 1.0 / sample_rate)
    omega = 2j * np.pi * freq
    velocity = np.fft.irfft(spectrum, n)
    acceleration = np.fft.irfft(spectrum * omega, n)
    with np.errstate(divide='ignore', invalid='ignore'):
        disp_spec = np.where(freq > 0, spectrum / np.where(freq > 0, omega, 1.0), 0.0)
    displacement = np.fft.irfft(disp_spec, n)
    return GroundMotion(sample_rate, displacement, velocity, acceleration, **kwargs)


def _random_spectrum(
    duration: float,
    rms: float,
    band: tuple[float, float],
    seed: int,
    sample_rate: float,
    name: str,
) -> np.ndarray:
    """One-sided spectrum of Gaussian noise, flat in ``band``, scaled to an exact rms."""
    n = _check_record(duration, sample_rate)
    lo, hi = _check_band(band, sample_rate)
    as_nonnegative(name, rms)
    rng = np.random.default_rng(seed)
    freq = np.fft.rfftfreq(n, 1.0 / sample_rate)
    inside = (freq >= lo) & (freq <= hi) & (freq > 0)
    if not inside.any():
        raise ParameterError(f'band {band} Hz holds no frequency line of a {duration} s record')
    spectrum = (rng.standard_normal(freq.size) + 1j * rng.standard_normal(freq.size)) * inside
    signal = np.fft.irfft(spectrum, n)
    return spectrum * (rms / np.sqrt(np.mean(signal**2)) if rms else 0.0)


def random_signal(
    duration: float,
    rms: float,
    band: tuple[float, float],
    seed: int = 0,
    sample_rate: float = 1000.0,
) -> np.ndarray:
    """Gaussian random signal with a flat spectrum in ``band`` [Hz] and an exact ``rms``.

    Used for the random valve voltages and desired pressures of the actuator identification
    (paper Section 3.2). The record is periodic.

    Examples
    --------
    >>> x = random_signal(10.0, 0.0313, (0.1, 50.0), seed=4)
    >>> round(float(np.sqrt(np.mean(x**2))), 6)
    0.0313
    """
    spectrum = _random_spectrum(duration, rms, band, seed, sample_rate, 'rms')
    return np.fft.irfft(spectrum, _check_record(duration, sample_rate))


def band_limited_random(
    duration: float,
    rms_velocity: float = 30e-6,
    band: tuple[float, float] = (0.5, 100.0),
    seed: int = 0,
    sample_rate: float = 1000.0,
) -> GroundMotion:
    """Gaussian random velocity with a flat spectrum in ``band`` and an exact rms.

    Parameters
    ----------
    duration : float
        Record length [s] (the record is periodic with this period).
    rms_velocity : float
        rms of the base velocity [m/s] (30e-6 in the paper's simulations).
    band : (float, float)
        Pass band of the velocity spectrum [Hz].
    seed : int
        Random seed.
    sample_rate : float
        [Hz].

    Examples
    --------
    >>> g = band_limited_random(10.0, 30e-6, seed=1)
    >>> round(g.rms_velocity() * 1e6, 9)
    30.0
    """
    spectrum = _random_spectrum(duration, rms_velocity, band, seed, sample_rate, 'rms_velocity')
    lo, hi = _check_band(band, sample_rate)
    n = _check_record(duration, sample_rate)
    return _from_velocity_spectrum(
        spectrum,
        n,
        sample_rate,
        description=f'band-limited random velocity {lo:g}-{hi:g} Hz, '
        f'{rms_velocity * 1e6:g} um/s rms, seed {seed}',
        meta={'kind': 'random', 'rms_velocity': rms_velocity, 'band': [lo, hi], 'seed': seed},
    )


def criterion_shaped(
    duration: float,
    criterion_name: str = 'VC-C',
    band: tuple[float, float] = (1.0, 100.0),
    seed: int = 0,
    sample_rate: float = 1000.0,
    scale: float = 1.0,
) -> GroundMotion:
    """Random velocity whose one-third octave band rms equals a vibration criterion.

    Every one-third octave band with its centre in ``band`` gets exactly the criterion's band
    velocity at its centre frequency (times ``scale``). Where the criterion is not defined
    (VC-A below 4 Hz, every criterion above 80 Hz) the nearest defined level is used.

    Examples
    --------
    >>> g = criterion_shaped(20.0, 'VC-C', seed=2)
    >>> g.meta['criterion']
    'VC-C'
    """
    n = _check_record(duration, sample_rate)
    lo, hi = _check_band(band, sample_rate)
    crit = criterion(criterion_name)
    centres, edges = third_octave_bands(max(lo, 1e-3), hi)
    rng = np.random.default_rng(seed)
    freq = np.fft.rfftfreq(n, 1.0 / sample_rate)
    spectrum = np.zeros(freq.size, dtype=complex)
    clipped = np.clip(centres, crit.lowest, crit.highest)
    levels = crit.level(clipped) * scale
    for (f_lo, f_hi), level in zip(edges, levels, strict=True):
        lines = (freq >= f_lo) & (freq < f_hi) & (freq > 0)
        if not lines.any():
            raise ParameterError(
                f'one-third octave band {f_lo:.3g}-{f_hi:.3g} Hz holds no line of a '
                f'{duration} s record; use a longer record'
            )
        coef = rng.standard_normal(lines.sum()) + 1j * rng.standard_normal(lines.sum())
        # Parseval for a real signal from one-sided lines: rms^2 = 2 sum |V|^2 / n^2
        band_rms = np.sqrt(2.0 * np.sum(np.abs(coef) ** 2)) / n
        spectrum[lines] = coef * (level / band_rms)
    return _from_velocity_spectrum(
        spectrum,
        n,
        sample_rate,
        description=f'random velocity shaped to {crit.name} per one-third octave '
        f'{lo:g}-{hi:g} Hz (x{scale:g}), seed {seed}',
        meta={'kind': 'criterion', 'criterion': crit.name, 'band': [lo, hi], 'seed': seed},
    )


def sine(
    duration: float, frequency: float, rms_velocity: float = 30e-6, sample_rate: float = 1000.0
) -> GroundMotion:
    """Sinusoidal base velocity ``sqrt(2) rms sin(2 pi f t)`` with analytic derivatives.

    Examples
    --------
    >>> g = sine(1.0, 5.0, 1e-5)
    >>> g.periodic
    True
    """
    n = _check_record(duration, sample_rate)
    f = as_positive('frequency', frequency, 'Hz')
    if f >= sample_rate / 2:
        raise ParameterError(f'frequency {f} Hz is not below Nyquist {sample_rate / 2} Hz')
    amp = np.sqrt(2.0) * as_nonnegative('rms_velocity', rms_velocity, 'm/s')
    w = 2 * np.pi * f
    t = np.arange(n) / sample_rate
    cycles = f * n / sample_rate
    return GroundMotion(
        sample_rate,
        -amp / w * np.cos(w * t),
        amp * np.sin(w * t),
        amp * w * np.cos(w * t),
        periodic=bool(abs(cycles - round(cycles)) < 1e-9),
        description=f'sine {f:g} Hz, {rms_velocity * 1e6:g} um/s rms',
        meta={'kind': 'sine', 'frequency': f, 'rms_velocity': rms_velocity},
    )


def sweep(
    duration: float,
    start: float = 0.5,
    stop: float = 100.0,
    rms_velocity: float = 30e-6,
    sample_rate: float = 1000.0,
) -> GroundMotion:
    """Exponential (log) sine sweep of constant velocity amplitude from ``start`` to ``stop`` Hz.

    Velocity and acceleration are analytic; displacement is the trapezoidal integral of the
    velocity with its mean removed.
    """
    n = _check_record(duration, sample_rate)
    f0 = as_positive('start', start, 'Hz')
    f1 = as_positive('stop', stop, 'Hz')
    if f1 <= f0 or f1 >= sample_rate / 2:
        raise ParameterError(f'sweep needs start < stop < Nyquist, got {f0}, {f1} Hz')
    amp = np.sqrt(2.0) * as_nonnegative('rms_velocity', rms_velocity, 'm/s')
    t = np.arange(n) / sample_rate
    rate = np.log(f1 / f0) / duration
    phase = 2 * np.pi * f0 * (np.exp(rate * t) - 1.0) / rate
    inst = 2 * np.pi * f0 * np.exp(rate * t)
    velocity = amp * np.sin(phase)
    acceleration = amp * inst * np.cos(phase)
    displacement = np.concatenate([[0.0], np.cumsum((velocity[1:] + velocity[:-1]) / 2)])
    displacement = displacement / sample_rate
    displacement -= displacement.mean()
    return GroundMotion(
        sample_rate,
        displacement,
        velocity,
        acceleration,
        periodic=False,
        description=f'log sweep {f0:g}-{f1:g} Hz in {duration:g} s, {rms_velocity * 1e6:g} um/s',
        meta={'kind': 'sweep', 'start': f0, 'stop': f1, 'rms_velocity': rms_velocity},
    )


def replay(
    acceleration: np.ndarray,
    sample_rate: float = 1000.0,
    highpass: float = 0.1,
    description: str = 'replayed acceleration',
) -> GroundMotion:
    """Use a recorded base acceleration [m/s^2] as the ground motion.

    Velocity and displacement come from integration in the frequency domain, with the lines
    below ``highpass`` Hz (and the mean) removed so that sensor offsets do not drift. The
    acceleration itself is kept as recorded, less its mean. The record is replayed once
    (not periodic).
    """
    acc = np.asarray(acceleration, dtype=float)
    if acc.ndim != 1 or acc.size < 4:
        raise ParameterError(
            f'replayed acceleration must be 1-D with >= 4 samples, got {acc.shape}'
        )
    if not np.all(np.isfinite(acc)):
        bad = int(np.flatnonzero(~np.isfinite(acc))[0])
        raise ParameterError(f'replayed acceleration has NaN/inf (first at sample {bad})')
    fs = as_positive('sample_rate', sample_rate, 'Hz')
    acc = acc - acc.mean()
    n = acc.size
    freq = np.fft.rfftfreq(n, 1.0 / fs)
    spec = np.fft.rfft(acc)
    keep = freq >= max(highpass, 1e-12)
    omega = 2j * np.pi * np.where(keep, freq, 1.0)
    velocity = np.fft.irfft(np.where(keep, spec / omega, 0.0), n)
    displacement = np.fft.irfft(np.where(keep, spec / omega**2, 0.0), n)
    return GroundMotion(
        fs,
        displacement,
        velocity,
        acc,
        periodic=False,
        description=description,
        meta={'kind': 'replay', 'highpass': highpass},
    )


#: Ground kinds accepted by :func:`from_config`.
GROUND_KINDS = ('random', 'criterion', 'sine', 'sweep', 'none')


def from_config(
    kind: str,
    duration: float,
    *,
    rms_velocity: float = 30e-6,
    band: tuple[float, float] = (0.5, 100.0),
    criterion_name: str = 'VC-C',
    frequency: float = 5.0,
    seed: int = 0,
    sample_rate: float = 1000.0,
) -> GroundMotion:
    """Build a ground motion from the parameters the simulator and the plant node share."""
    if kind == 'random':
        return band_limited_random(duration, rms_velocity, band, seed, sample_rate)
    if kind == 'criterion':
        return criterion_shaped(duration, criterion_name, band, seed, sample_rate)
    if kind == 'sine':
        return sine(duration, frequency, rms_velocity, sample_rate)
    if kind == 'sweep':
        return sweep(duration, band[0], band[1], rms_velocity, sample_rate)
    if kind == 'none':
        return band_limited_random(duration, 0.0, band, seed, sample_rate)
    raise ParameterError(f'ground kind must be one of {", ".join(GROUND_KINDS)}, got {kind!r}')
