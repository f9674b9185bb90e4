"""The DDS settings every pneutdc process starts with (Fast DDS only).

pneutdc ships one Fast DDS XML profile, :data:`PROFILE`: reliable writers send their
heartbeat every 20 ms instead of Fast DDS's default 3 s, so that a loop topic that lost
samples (a reader stalled under load) is repaired in tens of milliseconds instead of
stopping for up to a second (``docs/design.md``, finding F7). :func:`use_profile` points
Fast DDS at it before the process creates its DDS participant, unless the user chose a
profile file of their own.
"""

from __future__ import annotations

from collections.abc import MutableMapping
import os
from pathlib import Path

from pneutdc_common.errors import ConfigurationError

__all__ = ['PROFILE', 'PROFILE_VARIABLES', 'use_profile']

#: The profile file shipped with pneutdc_common.
PROFILE = Path(__file__).with_name('fastdds_profile.xml')
#: The variables Fast DDS 2.x reads its default profile file from (the first one set wins).
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
_FAST_DDS = ('', 'rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp')


def use_profile(environ: MutableMapping[str, str] | None = None) -> str | None:
    """Make Fast DDS load :data:`PROFILE`, unless a profile file is already chosen.

    Parameters
    ----------
    environ : mapping, optional
        The environment to change (default ``os.environ``, which the DDS library reads when
        the first participant is created: call this before ``rclpy.init``).

    Returns
    -------
    str or None
        The profile file Fast DDS will load: the user's own if one of
        :data:`PROFILE_VARIABLES` is set (left as it is), else :data:`PROFILE`. None when the
        RMW is not Fast DDS (``RMW_IMPLEMENTATION``): nothing is changed.

    Raises
    ------
    ConfigurationError
        When the user's profile file does not exist: Fast DDS would only log an error and
        run on its defaults (the 3 s heartbeat), so the setting would be ignored silently.

    Examples
    --------
    >>> env = {}
    >>> use_profile(env) == str(PROFILE) == env['FASTRTPS_DEFAULT_PROFILES_FILE']
    True
    >>> use_profile({'FASTDDS_DEFAULT_PROFILES_FILE': str(PROFILE)}) == str(PROFILE)
    True
    >>> use_profile({'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}) is None
    True
    """
    env = os.environ if environ is None else environ
    if env.get('RMW_IMPLEMENTATION', '') not in _FAST_DDS:
        return None
    for name in PROFILE_VARIABLES:
        if env.get(name):
            if not os.path.isfile(env[name]):
                raise ConfigurationError(
                    f'{name}={env[name]}: no such file (a Fast DDS profile file); unset it to '
                    f"use pneutdc's own ({PROFILE.name})"
                )
            return env[name]
    env[PROFILE_VARIABLES[0]] = str(PROFILE)
    return str(PROFILE)
