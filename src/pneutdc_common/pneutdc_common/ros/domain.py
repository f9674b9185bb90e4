"""ROS_DOMAIN_ID claims: a free domain for a graph, so parallel graphs never see each other.

With ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, graphs in different domains never see each
other. :func:`pick_domain_id` claims a free id with an exclusive ``flock`` on
``<tmp>/pneutdc-domain-<id>.lock``, held until the process exits or
:func:`release_domain_id`, so parallel test runs, demos and launches never share one.
The ids come from the range ROS 2 recommends on Linux (0-101, where the DDS ports of every
participant stay below the ephemeral range); 0, every ROS user's default, and the domain
exported in ``ROS_DOMAIN_ID`` are left to their owners.
"""

from __future__ import annotations

import fcntl
import os
import random
import tempfile

from pneutdc_common.errors import ConfigurationError

__all__ = ['AUTO_DOMAIN_RANGE', 'pick_domain_id', 'release_domain_id', 'resolve_domain_id']

#: Domain ids :func:`pick_domain_id` hands out (inclusive): ROS 2's Linux range 0-101
#: without 0.
AUTO_DOMAIN_RANGE = (1, 101)

_LOCKS: dict[int, int] = {}


def pick_domain_id(first: int = AUTO_DOMAIN_RANGE[0], last: int = AUTO_DOMAIN_RANGE[1]) -> int:
    """A ROS_DOMAIN_ID in [first, last] that no other pneutdc process on this machine holds.

    The id exported in ``ROS_DOMAIN_ID`` (the lab's own graph) is never picked.

    Raises
    ------
    ConfigurationError
        When every id in the range is taken.

    Examples
    --------
    >>> d = pick_domain_id()
    >>> 1 <= d <= 101
    True
    >>> release_domain_id(d)
    """
    exported = os.environ.get('ROS_DOMAIN_ID', '').strip()
    n = last - first + 1
    start = (os.getpid() + random.randrange(n)) % n
    for i in range(n):
        domain = first + (start + i) % n
        if domain in _LOCKS or str(domain) == exported:
            continue
        path = os.path.join(tempfile.gettempdir(), f'pneutdc-domain-{domain}.lock')
        fd = os.open(path, os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _LOCKS[domain] = fd
        return domain
    raise ConfigurationError(f'every ROS_DOMAIN_ID in {first}..{last} is in use')


def release_domain_id(domain: int) -> None:
    """Give back a domain id claimed by :func:`pick_domain_id`."""
    fd = _LOCKS.pop(domain, None)
    if fd is not None:
        os.close(fd)


#: The largest ROS_DOMAIN_ID ROS 2 accepts (DDS ports stay below 65535 up to it).
MAX_DOMAIN_ID = 232


def resolve_domain_id(value: str | None, default: str = 'inherit') -> int | None:
    """The domain a command runs its graph in, from ``--domain-id`` and ``ROS_DOMAIN_ID``.

    Parameters
    ----------
    value : str or None
        ``--domain-id`` as given: an id, ``'auto'`` (a free one, :func:`pick_domain_id`), or
        None (not given).
    default : {'inherit', 'auto'}
        Without ``--domain-id``: ``'inherit'`` runs in the environment's domain (the
        exported ``ROS_DOMAIN_ID``, or ROS's default 0; returns None); ``'auto'`` uses the
        exported ``ROS_DOMAIN_ID`` if there is one, else a free id.

    Raises
    ------
    ConfigurationError
        For an id that is not an integer in 0..232 (in ``--domain-id`` or the environment).

    Examples
    --------
    >>> resolve_domain_id('7')
    7
    >>> try:
    ...     resolve_domain_id('300')
    ... except ConfigurationError as exc:
    ...     print(str(exc)[:49])
    --domain-id 300: a ROS_DOMAIN_ID is an integer in
    """
    exported = os.environ.get('ROS_DOMAIN_ID', '').strip()
    if value is None:
        if exported:
            return _valid(exported, 'ROS_DOMAIN_ID=')
        return None if default == 'inherit' else pick_domain_id()
    if value == 'auto':
        return pick_domain_id()
    return _valid(value, '--domain-id ')


def _valid(text: str, what: str) -> int:
    try:
        domain = int(text)
    except ValueError:
        domain = -1
    if not 0 <= domain <= MAX_DOMAIN_ID:
        raise ConfigurationError(
            f'{what}{text}: a ROS_DOMAIN_ID is an integer in 0..{MAX_DOMAIN_ID} '
            '(0..101 recommended on Linux)'
        )
    return domain
