"""Domain ids: the exported ROS_DOMAIN_ID is respected, ``auto`` stays in 1..101."""

from __future__ import annotations

import pytest

from pneutdc_common.errors import ConfigurationError
from pneutdc_common.ros.domain import (
    pick_domain_id,
    release_domain_id,
    resolve_domain_id,
)


def test_auto_stays_in_the_range_ros_recommends_and_skips_the_exported_id(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', '5')
    got = [pick_domain_id() for _ in range(20)]  # (other runs may hold some ids)
    try:
        assert len(set(got)) == len(got)  # each claimed once
        assert all(1 <= d <= 101 for d in got) and 5 not in got and 0 not in got
    finally:
        for d in got:
            release_domain_id(d)


def test_the_exported_domain_is_used_when_no_domain_is_given(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', '42')
    assert resolve_domain_id(None) == 42
    assert resolve_domain_id(None, default='auto') == 42
    assert resolve_domain_id('17') == 17  # --domain-id beats the environment
    monkeypatch.delenv('ROS_DOMAIN_ID')
    assert resolve_domain_id(None) is None  # inherit: ROS's own default
    auto = resolve_domain_id(None, default='auto')
    assert auto is not None and 1 <= auto <= 101
    release_domain_id(auto)


@pytest.mark.parametrize('bad', ['-1', '233', 'seven', '1.5'])
def test_a_bad_domain_is_refused_naming_the_value(bad, monkeypatch):
    monkeypatch.delenv('ROS_DOMAIN_ID', raising=False)
    with pytest.raises(ConfigurationError, match=f'--domain-id {bad}: '):
        resolve_domain_id(bad)
    monkeypatch.setenv('ROS_DOMAIN_ID', bad)
    with pytest.raises(ConfigurationError, match=f'ROS_DOMAIN_ID={bad}: '):
        resolve_domain_id(None)
