"""Exceptions raised by pneutdc, with messages a lab engineer can act on.

Every exception names the quantity, the value received and what was expected. They subclass
the built-in ValueError or RuntimeError so that callers who do not know pneutdc can still
catch them in the usual way.
"""

from __future__ import annotations

__all__ = [
    'ConfigurationError',
    'InstabilityError',
    'ParameterError',
    'PneutdcError',
    'RecordError',
]


class PneutdcError(Exception):
    """Base class of every error raised by pneutdc."""


class ParameterError(PneutdcError, ValueError):
    """A parameter value is out of its physical or numerical range."""


class ConfigurationError(PneutdcError, ValueError):
    """A configuration file or a combination of parameters is not usable."""


class RecordError(PneutdcError, ValueError):
    """A measured record (array, bag, topic) cannot be analysed as asked."""


class InstabilityError(PneutdcError, RuntimeError):
    """A simulated or measured signal grew beyond its limit: the loop is unstable."""
