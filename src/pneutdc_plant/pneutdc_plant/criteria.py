"""Generic vibration criteria (VC curves, ISO 2631-2 based) and one-third octave bands.

Sources
-------
* C. G. Gordon, "Generic vibration criteria for vibration-sensitive equipment",
  Proc. SPIE 3786 (1999), Table 1 and Fig. 1 (VC-A..VC-E and the ISO curves).
* IEST-RP-CC012 (Institute of Environmental Sciences and Technology), same curves;
  VC-F..VC-M extend VC-E by halving each step (H. Amick et al., "Evolving criteria for
  research facilities: vibration", Proc. SPIE 5933, 2005).

Every criterion is an rms velocity per one-third octave band. VC-C..VC-M are flat from
1 to 80 Hz. VC-A, VC-B and the ISO curves are flat from 8 to 80 Hz and, from 4 to 8 Hz,
keep a constant acceleration (velocity x 8 Hz / f), as in Gordon's Fig. 1; pneutdc
evaluates them only where they are defined.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pneutdc_common.errors import ParameterError

__all__ = [
    'CRITERIA',
    'Criterion',
    'criterion',
    'third_octave_bands',
]


@dataclass(frozen=True)
class Criterion:
    """One vibration criterion curve.

    Parameters
    ----------
    name : str
        'VC-C', 'ISO office', ...
    velocity : float
        rms velocity per one-third octave band on the flat part [m/s].
    flat_from : float
        Lowest frequency of the flat part [Hz].
    lowest : float
        Lowest frequency where the curve is defined [Hz]; below ``flat_from`` the velocity
        rises as ``velocity * flat_from / f`` (constant acceleration).
    highest : float
        Highest frequency where the curve is defined [Hz].
    use : str
        What the criterion is adequate for (Gordon 1999, Table 1), abridged.
    """

    name: str
    velocity: float
    flat_from: float
    lowest: float
    highest: float = 80.0
    use: str = ''

    def level(self, frequency: np.ndarray | float) -> np.ndarray:
        """Criterion rms band velocity [m/s] at ``frequency`` [Hz]; NaN where undefined."""
        f = np.asarray(frequency, dtype=float)
        with np.errstate(divide='ignore', invalid='ignore'):
            v = np.where(f >= self.flat_from, self.velocity, self.velocity * self.flat_from / f)
        return np.where((f >= self.lowest * 0.999) & (f <= self.highest * 1.001), v, np.nan)


def _vc_table() -> dict[str, Criterion]:
    um = 1e-6
    table = {
        'ISO workshop': Criterion(
            'ISO workshop', 800 * um, 8.0, 4.0, use='distinctly perceptible'
        ),
        'ISO office': Criterion('ISO office', 400 * um, 8.0, 4.0, use='perceptible, offices'),
        'ISO residential day': Criterion(
            'ISO residential day', 200 * um, 8.0, 4.0, use='barely perceptible, sleep areas'
        ),
        'ISO operating theatre': Criterion(
            'ISO operating theatre', 100 * um, 8.0, 4.0, use='microscopes to 100x'
        ),
        'VC-A': Criterion('VC-A', 50 * um, 8.0, 4.0, use='microscopes to 400x, optical balances'),
        'VC-B': Criterion('VC-B', 25 * um, 8.0, 4.0, use='microscopes to 1000x, 3 um lithography'),
        'VC-C': Criterion('VC-C', 12.5 * um, 1.0, 1.0, use='TEM/SEM, E-beam to 1 um detail'),
        'VC-D': Criterion('VC-D', 6.25 * um, 1.0, 1.0, use='most demanding electron microscopes'),
        'VC-E': Criterion('VC-E', 3.12 * um, 1.0, 1.0, use='most demanding, long-path lasers'),
    }
    # VC-F..VC-M (IEST-RP-CC012.2 / Amick 2005): VC-E halved each step, as published.
    for letter, level in zip(
        'FGHIJKLM', (1.56, 0.78, 0.39, 0.195, 0.097, 0.048, 0.024, 0.012), strict=True
    ):
        table[f'VC-{letter}'] = Criterion(f'VC-{letter}', level * um, 1.0, 1.0)
    return table


#: All criteria by name, from the most lenient (ISO workshop) to the most stringent (VC-M).
CRITERIA: dict[str, Criterion] = _vc_table()


def criterion(name: str) -> Criterion:
    """Look up a criterion by name ('VC-C', 'vc-c' and 'ISO office' all work).

    Raises
    ------
    ParameterError
        For an unknown name, listing the known ones.
    """
    for key, value in CRITERIA.items():
        if key.lower() == name.strip().lower():
            return value
    raise ParameterError(f'unknown vibration criterion {name!r}; known: {", ".join(CRITERIA)}')


def third_octave_bands(low: float = 1.0, high: float = 100.0) -> tuple[np.ndarray, np.ndarray]:
    """Base-10 one-third octave bands whose centres lie in [low, high] Hz (IEC 61260-1).

    Returns
    -------
    centres : numpy.ndarray
        Exact centre frequencies 10^(n/10) [Hz].
    edges : numpy.ndarray
        Shape (n, 2): lower and upper band edges, centre x 10^(-/+1/20) [Hz].

    Examples
    --------
    >>> c, e = third_octave_bands(1.0, 10.0)
    >>> [round(float(x), 2) for x in c[:4]]
    [1.0, 1.26, 1.58, 2.0]
    """
    if not 0 < low < high:
        raise ParameterError(f'band limits must satisfy 0 < low < high, got {low}, {high}')
    n = np.arange(np.ceil(10 * np.log10(low) - 1e-9), np.floor(10 * np.log10(high) + 1e-9) + 1)
    centres = 10.0 ** (n / 10.0)
    edges = np.column_stack([centres * 10 ** (-1 / 20), centres * 10 ** (1 / 20)])
    return centres, edges
