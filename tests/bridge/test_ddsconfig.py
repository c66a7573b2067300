"""Cyclone DDS configuration: the Fast DDS 3 setting added to whatever ``CYCLONEDDS_URI`` holds, and the loopback
configuration beside it (pure logic on an environment mapping; the real exchange with Fast DDS 3 is in
tests/simfleet/standins/test_rclpy_interop.py)."""

from __future__ import annotations

from bridge.ddsconfig import FASTDDS3_COMPAT_XML, LOOPBACK_XML, fastdds3_problem, use_fastdds3_compat, use_loopback


def test_the_fastdds3_setting_is_added_once_to_any_configuration() -> None:
    env: dict[str, str] = {}
    assert use_fastdds3_compat(env, version=(11, 0, 1))
    assert env["CYCLONEDDS_URI"] == FASTDDS3_COMPAT_XML
    site = {"CYCLONEDDS_URI": "file:///etc/cyclonedds.xml"}
    assert use_fastdds3_compat(site, version=(11, 0, 1))
    assert use_fastdds3_compat(site, version=(11, 0, 1))
    assert site["CYCLONEDDS_URI"] == f"file:///etc/cyclonedds.xml,{FASTDDS3_COMPAT_XML}"


def test_loopback_and_fastdds3_settings_combine_in_either_order() -> None:
    first: dict[str, str] = {}
    use_loopback(first)
    use_fastdds3_compat(first, version=(11, 0))
    second: dict[str, str] = {}
    use_fastdds3_compat(second, version=(11, 0))
    use_loopback(second)
    assert first["CYCLONEDDS_URI"] == second["CYCLONEDDS_URI"] == f"{LOOPBACK_XML},{FASTDDS3_COMPAT_XML}"
    site = {"CYCLONEDDS_URI": "file:///etc/cyclonedds.xml"}
    use_loopback(site)
    assert site["CYCLONEDDS_URI"] == "file:///etc/cyclonedds.xml"  # a site's own configuration wins


def test_an_older_cyclonedds_is_left_alone_and_the_reason_is_one_line() -> None:
    env: dict[str, str] = {}
    assert not use_fastdds3_compat(env, version=(0, 10, 5))
    assert env == {}
    reason = fastdds3_problem((0, 10, 5))
    assert reason is not None and "\n" not in reason
    assert "0.10.5" in reason and "Fast DDS 3" in reason and "cyclonedds>=11" in reason
    assert fastdds3_problem((11, 0, 1)) is None
