"""Discrete filters stepped one sample at a time on plain floats.

* :class:`SecondOrderSections`: any IIR filter in second-order sections (direct form II
  transposed, as :func:`scipy.signal.sosfilt`), e.g. the 40 Hz Butterworth of Section 3.1;
* :class:`FirstOrderSection`: y_k = b0 x_k + b1 x_k-1 - a1 y_k-1;
* :func:`modified_integrator`: 1/(s + a) of Eq. (12) (a = 0 gives the ideal integrator);
* :func:`realisable_derivative`: s/(tau s + 1), or the backward difference when tau = 0.

Each filter also has :meth:`process` for whole arrays; it runs the same recursion with
:func:`scipy.signal.sosfilt` / :func:`scipy.signal.lfilter` and agrees with stepping to
rounding error (the tests check 1e-12).
"""

from __future__ import annotations

from collections.abc import Sequence
import math

import numpy as np
from scipy import signal

from pneutdc_common.errors import ParameterError
from pneutdc_common.validation import as_nonnegative, as_positive

__all__ = [
    'INTEGRATOR_METHODS',
    'FirstOrderSection',
    'SecondOrderSections',
    'butterworth_lowpass',
    'modified_integrator',
    'realisable_derivative',
]

#: Discretisations offered for the modified integrator (scipy.signal.cont2discrete names).
INTEGRATOR_METHODS = ('bilinear', 'backward_diff', 'zoh')


class SecondOrderSections:
    """IIR filter in second-order sections, direct form II transposed.

    Parameters
    ----------
    sos : array_like, shape (n_sections, 6)
        Sections [b0, b1, b2, 1, a1, a2] as returned by ``scipy.signal.butter(output='sos')``.

    Examples
    --------
    >>> f = butterworth_lowpass(40.0, 1000.0)
    >>> y = [f.step(1.0) for _ in range(2000)]
    >>> round(y[-1], 12)                       # unit DC gain
    1.0
    """

    def __init__(self, sos: np.ndarray) -> None:
        sos = np.atleast_2d(np.asarray(sos, dtype=float))
        if sos.ndim != 2 or sos.shape[1] != 6:
            raise ParameterError(f'sos must have shape (n, 6), got {sos.shape}')
        if not np.allclose(sos[:, 3], 1.0):
            raise ParameterError('sos sections must be normalised (a0 = 1)')
        self.sos = sos
        self._coef = [tuple(float(v) for v in (s[0], s[1], s[2], s[4], s[5])) for s in sos]
        self._state = [[0.0, 0.0] for _ in self._coef]

    def reset(self, value: float = 0.0) -> None:
        """Set the state to the steady state of a constant input ``value``."""
        zi = signal.sosfilt_zi(self.sos) * value
        self._state = [[float(a), float(b)] for a, b in zi]

    def get_state(self) -> list[float]:
        """The two state variables of every section, in order.

        (:class:`~pneutdc_common.state.Stateful`)
        """
        return [v for sec in self._state for v in sec]

    def set_state(self, values: Sequence[float]) -> None:
        """Set the section states from :meth:`get_state`'s layout."""
        if len(values) != 2 * len(self._state):
            raise ValueError(f'{2 * len(self._state)} state values expected, got {len(values)}')
        self._state = [[float(values[i]), float(values[i + 1])] for i in range(0, len(values), 2)]

    def step(self, x: float) -> float:
        """Filter one sample."""
        for (b0, b1, b2, a1, a2), st in zip(self._coef, self._state, strict=True):
            y = b0 * x + st[0]
            st[0] = b1 * x - a1 * y + st[1]
            st[1] = b2 * x - a2 * y
            x = y
        return x

    def process(self, x: np.ndarray) -> np.ndarray:
        """Filter an array, continuing from (and updating) the current state."""
        zi = np.array(self._state, dtype=float)
        y, zf = signal.sosfilt(self.sos, np.asarray(x, dtype=float), zi=zi)
        self._state = [[float(a), float(b)] for a, b in zf]
        return y


class FirstOrderSection:
    """y_k = b0 x_k + b1 x_{k-1} - a1 y_{k-1}.

    Examples
    --------
    >>> integ = modified_integrator(0.0, 1000.0)     # ideal trapezoidal integrator
    >>> sum(integ.step(1.0) for _ in range(1)) > 0
    True
    """

    def __init__(self, b0: float, b1: float, a1: float) -> None:
        self.b0, self.b1, self.a1 = float(b0), float(b1), float(a1)
        self._x = 0.0
        self._y = 0.0

    def reset(self, x: float = 0.0, y: float = 0.0) -> None:
        """Set the previous input and output."""
        self._x, self._y = float(x), float(y)

    def get_state(self) -> list[float]:
        """[last input, last output] (:class:`~pneutdc_common.state.Stateful`)."""
        return [self._x, self._y]

    def set_state(self, values: Sequence[float]) -> None:
        """Set [last input, last output]."""
        self._x, self._y = (float(v) for v in values)

    @property
    def output(self) -> float:
        """Last output."""
        return self._y

    def step(self, x: float) -> float:
        """Filter one sample."""
        y = self.b0 * x + self.b1 * self._x - self.a1 * self._y
        self._x, self._y = x, y
        return y

    def process(self, x: np.ndarray) -> np.ndarray:
        """Filter an array, continuing from (and updating) the current state."""
        x = np.asarray(x, dtype=float)
        if x.size == 0:
            return x.copy()
        b, a = [self.b0, self.b1], [1.0, self.a1]
        zi = np.array([self.b1 * self._x - self.a1 * self._y])
        y, _ = signal.lfilter(b, a, x, zi=zi)
        self._x, self._y = float(x[-1]), float(y[-1])
        return y


def butterworth_lowpass(cutoff: float, sample_rate: float, order: int = 2) -> SecondOrderSections:
    """Butterworth low-pass in second-order sections (Section 3.1: 2nd order, 40 Hz).

    Parameters
    ----------
    cutoff : float
        -3 dB frequency [Hz]; must be below the Nyquist frequency.
    sample_rate : float
        [Hz].
    order : int
        Filter order (the paper uses 2).
    """
    fs = as_positive('sample_rate', sample_rate, 'Hz')
    fc = as_positive('lowpass_cutoff', cutoff, 'Hz')
    if fc >= fs / 2:
        raise ParameterError(
            f'lowpass_cutoff {fc:g} Hz must be below the Nyquist frequency {fs / 2:g} Hz'
        )
    if int(order) != order or order < 1:
        raise ParameterError(f'lowpass_order must be a whole number >= 1, got {order!r}')
    return SecondOrderSections(signal.butter(int(order), fc, fs=fs, output='sos'))


def modified_integrator(
    corner: float, sample_rate: float, method: str = 'bilinear'
) -> FirstOrderSection:
    """The modified integrator 1/(s + a) of Eq. (12), a = 2 pi ``corner``.

    Parameters
    ----------
    corner : float
        Corner frequency a / 2 pi [Hz]; the paper uses 0.5 Hz. 0 gives the ideal integrator.
    sample_rate : float
        [Hz].
    method : {'bilinear', 'backward_diff', 'zoh'}
        Discretisation (scipy.signal.cont2discrete); bilinear (trapezoidal) by default.

    Notes
    -----
    Its DC gain is 1/a, so an accelerometer offset e produces a bounded velocity error e/a
    and displacement error e/a^2 instead of the ramp and parabola of 1/s.

    Examples
    --------
    >>> mi = modified_integrator(0.5, 1000.0)
    >>> y = [mi.step(1.0) for _ in range(20000)]
    >>> round(y[-1] * 2 * math.pi * 0.5, 6)         # DC gain 1/a
    1.0
    """
    fs = as_positive('sample_rate', sample_rate, 'Hz')
    a = 2.0 * math.pi * as_nonnegative('integrator_corner', corner, 'Hz')
    if a >= math.pi * fs:
        raise ParameterError(
            f'integrator_corner {corner:g} Hz must be below Nyquist {fs / 2:g} Hz'
        )
    if method not in INTEGRATOR_METHODS:
        raise ParameterError(
            f'integrator_method must be one of {", ".join(INTEGRATOR_METHODS)}, got {method!r}'
        )
    num, den, _ = signal.cont2discrete(([1.0], [1.0, a]), 1.0 / fs, method=method)
    b0, b1 = np.ravel(num)  # a first-order numerator over den's two powers of z, every method
    return FirstOrderSection(float(b0), float(b1), float(den[1]))


def realisable_derivative(cutoff: float, sample_rate: float) -> FirstOrderSection:
    """Derivative s/(tau s + 1), tau = 1/(2 pi ``cutoff``); backward difference if cutoff = 0.

    Parameters
    ----------
    cutoff : float
        Corner of the derivative's low-pass [Hz], below Nyquist; 0 for (x_k - x_k-1) fs.
    sample_rate : float
        [Hz].

    Examples
    --------
    >>> d = realisable_derivative(0.0, 1000.0)
    >>> d.step(0.0), d.step(1e-3)                # ramp of slope 1
    (0.0, 1.0)
    """
    fs = as_positive('sample_rate', sample_rate, 'Hz')
    fc = as_nonnegative('derivative_cutoff', cutoff, 'Hz')
    if fc == 0.0:
        return FirstOrderSection(fs, -fs, 0.0)
    if fc >= fs / 2:
        raise ParameterError(f'derivative_cutoff {fc:g} Hz must be below Nyquist {fs / 2:g} Hz')
    tau = 1.0 / (2.0 * math.pi * fc)
    num, den, _ = signal.cont2discrete(([1.0, 0.0], [tau, 1.0]), 1.0 / fs, method='bilinear')
    num = np.atleast_1d(np.squeeze(num))
    return FirstOrderSection(float(num[0]), float(num[1]), float(den[1]))
