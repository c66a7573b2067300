"""The one place a Zenoh config is built: scouting off, endpoints, TLS and access control passed through."""

from __future__ import annotations

from pathlib import Path

import pytest
import zenoh

from agent.errors import ConfigError
from agent.zconfig import Mode, TlsSettings, ZenohSettings, build_config, config_dict, load_zenoh_file, router_config

CONFIGS = Path(__file__).resolve().parents[2] / "configs" / "zenoh"


def test_multicast_scouting_is_always_off() -> None:
    modes: tuple[Mode, ...] = ("client", "peer", "router")
    for mode in modes:
        cfg = build_config(mode, connect=["tcp/127.0.0.1:7447"])
        assert cfg.get_json("scouting/multicast/enabled") == "false"
        assert cfg.get_json("mode") == f'"{mode}"'


def test_tls_fields_map_onto_zenoh_transport_link_tls(tmp_path: Path) -> None:
    tls = TlsSettings(
        root_ca_certificate=tmp_path / "ca.pem",
        listen_certificate=tmp_path / "router.pem",
        listen_private_key=tmp_path / "router.key",
        connect_certificate=tmp_path / "robot.pem",
        connect_private_key=tmp_path / "robot.key",
        enable_mtls=True,
    )
    cfg = build_config("router", listen=["tls/127.0.0.1:7447"], tls=tls)
    for name in (
        "root_ca_certificate",
        "listen_certificate",
        "listen_private_key",
        "connect_certificate",
        "connect_private_key",
    ):
        assert cfg.get_json(f"transport/link/tls/{name}") == f'"{getattr(tls, name)}"'
    assert cfg.get_json("transport/link/tls/enable_mtls") == "true"


def test_access_control_is_passed_through_to_the_router() -> None:
    acl = {
        "enabled": True,
        "default_permission": "deny",
        "rules": [{"id": "r", "messages": ["put"], "flows": ["ingress"], "permission": "allow", "key_exprs": ["a/**"]}],
        "subjects": [{"id": "s", "cert_common_names": ["tb3_0"]}],
        "policies": [{"rules": ["r"], "subjects": ["s"]}],
    }
    cfg = router_config(ZenohSettings(router=["tcp/127.0.0.1:7447"], access_control=acl))
    assert cfg.get_json("access_control/enabled") == "true"
    assert cfg.get_json("access_control/default_permission") == '"deny"'
    assert "access_control" not in config_dict("client", connect=["tcp/127.0.0.1:7447"])


def test_bad_endpoints_and_refused_settings_name_the_source() -> None:
    with pytest.raises(ConfigError, match=r"fleet\.yaml: zenoh: 'localhost:7447' is not a Zenoh endpoint"):
        build_config("client", connect=["localhost:7447"], source="fleet.yaml")
    with pytest.raises(ValueError):
        ZenohSettings(router=["nope"])
    with pytest.raises(ValueError):
        ZenohSettings(router=[])


def test_shipped_zenoh_files_load() -> None:
    files = sorted(CONFIGS.glob("*.json5"))
    assert files
    for f in files:
        cfg = load_zenoh_file(f)
        assert isinstance(cfg, zenoh.Config)
        assert cfg.get_json("scouting/multicast/enabled") == "false"


@pytest.mark.parametrize(
    "endpoint",
    ["tcp/127.0.0.1:7447", "tls/base.lab:7447", "tcp/[::1]:7447", "udp/127.0.0.2:1#iface=lo", "unixsock-stream/x"],
)
def test_valid_endpoints_pass(endpoint: str) -> None:
    from agent.zconfig import check_endpoint

    assert check_endpoint(endpoint) == endpoint


@pytest.mark.parametrize("endpoint", ["tcp/127.0.0.1:0", "tcp/127.0.0.1:65536", "tcp/1.2.3.256:7447", "tcp/host", "x"])
def test_invalid_endpoints_are_refused(endpoint: str) -> None:
    from agent.zconfig import check_endpoint

    with pytest.raises(ValueError):
        check_endpoint(endpoint)


def test_a_zenoh_file_nested_too_deep_is_one_line_not_a_crash(tmp_path: Path) -> None:
    """Zenoh's JSON5 parser recurses: 100,000 levels crashed ``triform router --config`` with SIGSEGV."""
    from agent.zconfig import json5_depth_problem, load_zenoh_file

    deep = tmp_path / "deep.json5"
    deep.write_text("{a: " * 100_000 + "1" + "}" * 100_000)
    with pytest.raises(ConfigError) as err:
        load_zenoh_file(deep)
    assert str(err.value) == f"{deep}: nested more than 64 levels deep (line 1)"
    quoted = "{a: \"[[[[\", b: '{{\\'{{', // [[[[\n /* {{{{\n */ c: [[1]]}"
    assert json5_depth_problem(quoted, 3) is None
    assert json5_depth_problem("\n\n{a:\n[[[1]]]}", 3) == "nested more than 3 levels deep (line 4)"
