"""The contract for reading and writing the dynamic state of a core object.

A core object that holds dynamic state (a filter section, the isolator, the valve, the TDC's
delay line, the closed loop) implements :class:`Stateful`: its state as a flat list of floats
and back. The offline simulator's linearisation
(:func:`pneutdc_analysis.simulator.linearise`) steps the loop from unit states through this
contract only, never through another object's private attributes.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

__all__ = ['Stateful', 'concat_state', 'split_state']


@runtime_checkable
class Stateful(Protocol):
    """An object whose dynamic state is a flat vector of floats.

    ``set_state(get_state())`` leaves the object unchanged; ``len(get_state())`` is
    constant for an object's lifetime. Only the variables the dynamics act on are included
    (not counters, not the parameters).
    """

    def get_state(self) -> list[float]:
        """The state variables, in a fixed order."""
        ...

    def set_state(self, values: Sequence[float]) -> None:
        """Set the state from values in the order of :meth:`get_state`."""
        ...


def concat_state(parts: Sequence[Stateful]) -> list[float]:
    """The states of ``parts``, one after the other."""
    return [v for part in parts for v in part.get_state()]


def split_state(parts: Sequence[Stateful], values: Sequence[float]) -> None:
    """Set the states of ``parts`` from ``values`` laid out as :func:`concat_state` does.

    Examples
    --------
    >>> class Cell:
    ...     def __init__(self, n): self.v = [0.0] * n
    ...     def get_state(self): return list(self.v)
    ...     def set_state(self, values): self.v = list(values)
    >>> a, b = Cell(1), Cell(2)
    >>> split_state([a, b], [1.0, 2.0, 3.0]); concat_state([a, b])
    [1.0, 2.0, 3.0]
    """
    offset = 0
    for part in parts:
        n = len(part.get_state())
        part.set_state(values[offset : offset + n])
        offset += n
    if offset != len(values):
        raise ValueError(f'state has {offset} values, got {len(values)}')
