"""OPC UA security against a real virtual DCS process: Basic256Sha256 Sign&Encrypt with a
trusted client certificate and a password works; an untrusted certificate, an anonymous
session and an unencrypted connection are refused (certificates made in a tmp folder)."""

from __future__ import annotations

import time

import pytest
from opcua_harness import DcsProcess, dcs_args, free_port, make_pki

from chem_apc.plant_io.client import ClientSecurity, PlantClient
from chem_apc.plant_io.tagmap import load_tag_map
from chem_apc.ros.isolation import default_env  # noqa: F401 - same sys.path as the ROS tests

TAGS = load_tag_map(__import__("opcua_harness").REPO / "config" / "tagmap_cstr.yaml")


@pytest.fixture(scope="module")
def secure_dcs(tmp_path_factory):
    root = tmp_path_factory.mktemp("pki")
    pki = make_pki(root)
    endpoint = f"opc.tcp://127.0.0.1:{free_port()}/chem_apc/dcs"
    dcs = DcsProcess(endpoint, dcs_args(pki, rtf=20.0), root / "dcs.log")
    yield endpoint, pki
    dcs.stop()


def _attempt(endpoint: str, security: ClientSecurity, wait_s: float = 8.0) -> PlantClient:
    client = PlantClient(endpoint, TAGS, security, timeout_s=2.0, reconnect_s=0.3)
    client.start()
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline and not (client.connected or client.last_error):
        time.sleep(0.05)
    client.stop()
    return client


def test_trusted_certificate_with_password_connects_and_reads(secure_dcs):
    endpoint, pki = secure_dcs
    sec = ClientSecurity(
        str(pki["gateway_cert"]), str(pki["gateway_key"]), str(pki["dcs_cert"]), "apc", "s3cret"
    )
    client = PlantClient(endpoint, TAGS, sec)
    client.start()
    deadline = time.monotonic() + 15.0
    while time.monotonic() < deadline and "cv:T" not in client.latest():
        time.sleep(0.05)
    latest = client.latest()
    client.stop()
    assert client.connections == 1, client.last_error
    assert 355.0 < latest["cv:T"].value < 365.0 and latest["cv:T"].status == 0


@pytest.mark.parametrize(
    "case",
    ["untrusted certificate", "anonymous", "wrong password", "unencrypted"],
)
def test_refused(secure_dcs, case):
    endpoint, pki = secure_dcs
    gw = (str(pki["gateway_cert"]), str(pki["gateway_key"]), str(pki["dcs_cert"]))
    security = {
        "untrusted certificate": ClientSecurity(
            str(pki["intruder_cert"]), str(pki["intruder_key"]), gw[2], "apc", "s3cret"
        ),
        "anonymous": ClientSecurity(*gw),
        "wrong password": ClientSecurity(*gw, "apc", "guess"),
        "unencrypted": ClientSecurity(allow_insecure_connection=True),
    }[case]
    client = _attempt(endpoint, security)
    assert client.connections == 0 and not client.connected
    expected = {
        "untrusted certificate": "BadCertificateUntrusted",
        "anonymous": "BadIdentityTokenRejected",
        "wrong password": "BadUserAccessDenied",
        "unencrypted": "No matching endpoints",  # the DCS offers no None endpoint
    }[case]
    assert expected in client.last_error, client.last_error


def test_the_gateway_refuses_to_start_unencrypted_unless_told(tmp_path):
    from rosharness import CONFIG, NodeProc, write_yaml

    params = write_yaml(
        tmp_path / "gateway.yaml",
        "/cstr/opcua_gateway_node:\n  ros__parameters:\n    model: nonlinear_cstr\n"
        f"    tag_map: {CONFIG / 'tagmap_cstr.yaml'}\n",
    )
    node = NodeProc("opcua_gateway_node", params, log_dir=tmp_path)
    assert node.wait(60.0) == 2
    assert "allow_insecure_connection: true" in node.output()
