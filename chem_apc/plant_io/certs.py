"""Self-signed OPC UA application certificates (``chem_apc_certs``), never committed.

::

    chem_apc_certs --out ~/.chem_apc/pki --name gateway --uri urn:chem_apc:gateway --client
    chem_apc_certs --out ~/.chem_apc/pki --name dcs --uri urn:chem_apc:virtual_dcs --server

writes ``<name>_key.pem`` (RSA 2048, PKCS#8, mode 0600) and ``<name>_cert.der`` (X.509,
SHA-256, valid ``--days`` days) with the application URI and the host name in the subject
alternative names, as OPC UA Part 6 6.2.2 asks. The DCS trusts a client by finding its
certificate in its trust folder (``trusted_dir``); the gateway pins the DCS's certificate
(``server_certificate``). A plant's IT department issues the production certificates from
its own CA; these serve commissioning and tests.
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
from pathlib import Path

from asyncua.crypto.cert_gen import (
    dump_private_key_as_pem,
    generate_private_key,
    generate_self_signed_app_certificate,
)
from cryptography import x509
from cryptography.hazmat.primitives.serialization import Encoding
from cryptography.x509.oid import ExtendedKeyUsageOID

GATEWAY_URI = "urn:chem_apc:gateway"
DCS_URI = "urn:chem_apc:virtual_dcs"


def make_certificate(
    out: str | Path, name: str, uri: str, server: bool, days: int = 365
) -> tuple[Path, Path]:
    """Write ``<name>_key.pem`` and ``<name>_cert.der`` into ``out``; return their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    key = generate_private_key()
    host = socket.gethostname()
    names = [x509.UniformResourceIdentifier(uri), x509.DNSName(host), x509.DNSName("localhost")]
    use = [ExtendedKeyUsageOID.SERVER_AUTH if server else ExtendedKeyUsageOID.CLIENT_AUTH]
    cert = generate_self_signed_app_certificate(key, name, {}, names, extended=use, days=days)
    key_path, cert_path = out / f"{name}_key.pem", out / f"{name}_cert.der"
    key_path.write_bytes(dump_private_key_as_pem(key))
    os.chmod(key_path, 0o600)
    cert_path.write_bytes(cert.public_bytes(Encoding.DER))
    return key_path, cert_path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="chem_apc_certs",
        description="Generate a self-signed OPC UA application certificate and key "
        "(for the gateway: --client; for a DCS or the virtual DCS: --server).",
    )
    parser.add_argument("--out", required=True, help="folder for <name>_key.pem, <name>_cert.der")
    parser.add_argument("--name", required=True, help="file stem and certificate common name")
    parser.add_argument("--uri", required=True, help="OPC UA application URI (SAN)")
    role = parser.add_mutually_exclusive_group(required=True)
    role.add_argument("--client", action="store_true", help="client certificate (the gateway)")
    role.add_argument("--server", action="store_true", help="server certificate (the DCS)")
    parser.add_argument("--days", type=int, default=365, help="validity [days] (default 365)")
    args = parser.parse_args(argv)
    key, cert = make_certificate(args.out, args.name, args.uri, args.server, args.days)
    print(f"wrote {key} and {cert}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
