"""Certificates for a run's TLS links (``[network] tls = true``), made fresh per run.

A throw-away CA and one server certificate for the world's router, with the router's
address as subject alternative name (clients check it). Uses the ``openssl`` command; the
private keys are written with mode 0600 and never leave the run directory (ssh hosts get
them through stdin, see ``specs.copy_argv``).
"""

from __future__ import annotations

import ipaddress
import os
import subprocess
from pathlib import Path


def _san(address: str) -> str:
    try:
        ipaddress.ip_address(address)
        return f"IP:{address}"
    except ValueError:
        return f"DNS:{address}"


def make_certs(directory: str, address: str, days: int = 2) -> dict[str, str]:
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    os.chmod(d, 0o700)
    ca_key, ca, key, csr, crt = (str(d / n) for n in ("ca.key", "ca.pem", "world.key",
                                                      "world.csr", "world.pem"))
    ext = d / "ext.cnf"
    ext.write_text(f"subjectAltName={_san(address)},IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
                   "keyUsage=digitalSignature,keyEncipherment\nextendedKeyUsage=serverAuth\n")
    run = lambda *a: subprocess.run(["openssl", *a], check=True, capture_output=True, timeout=60)
    old = os.umask(0o077)
    try:
        run("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
            "-nodes", "-keyout", ca_key, "-out", ca, "-days", str(days), "-subj", "/CN=swarm-mesh run CA")
        run("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
            "-keyout", key, "-out", csr, "-subj", f"/CN={address}")
        run("x509", "-req", "-in", csr, "-CA", ca, "-CAkey", ca_key, "-CAcreateserial",
            "-out", crt, "-days", str(days), "-extfile", str(ext))
    finally:
        os.umask(old)
    return {"ca": ca, "key": key, "cert": crt}
