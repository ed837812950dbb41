"""Certificates made at test time with the ``openssl`` command line (never committed).

The commands are the ones ``docs/deployment.md`` tells an operator to run: an EC P-256
certificate authority, and leaf certificates it signs, each usable as a TLS server
(the coordinator) and a TLS client (workers, submitters) — the shape rustls, behind
Zenoh's ``tls`` links, accepts: a CA with ``CA:TRUE`` and ``keyCertSign``, leaves with
``CA:FALSE``, both extended key usages, and the names they answer to as subjectAltNames.
"""

from __future__ import annotations

import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

OPENSSL = shutil.which("openssl")
DAYS = "2"


@dataclass(frozen=True)
class Identity:
    """A private key and the certificate for it (PEM files)."""

    key: Path
    cert: Path


def _openssl(*args: str | Path) -> None:
    if OPENSSL is None:
        raise RuntimeError("the openssl command is not installed")
    proc = subprocess.run([OPENSSL, *map(str, args)], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"openssl {' '.join(map(str, args))} failed:\n{proc.stderr}")


def make_ca(directory: Path, name: str) -> Identity:
    """A self-signed certificate authority ``<name>.pem`` with its key ``<name>.key``."""
    ca = Identity(directory / f"{name}.key", directory / f"{name}.pem")
    _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
             "-days", DAYS, "-subj", f"/CN={name}", "-keyout", ca.key, "-out", ca.cert,
             "-addext", "basicConstraints=critical,CA:TRUE", "-addext", "keyUsage=critical,keyCertSign,cRLSign")
    return ca


def make_leaf(directory: Path, name: str, ca: Identity, names: list[str]) -> Identity:
    """A key and certificate for ``name`` signed by ``ca``; ``names`` are its subjectAltNames
    (``DNS:host`` or ``IP:address``: what a client connecting to it writes in its endpoint)."""
    leaf = Identity(directory / f"{name}.key", directory / f"{name}.pem")
    csr = directory / f"{name}.csr"
    ext = directory / f"{name}.ext"
    _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
             "-subj", f"/CN={name}", "-keyout", leaf.key, "-out", csr)
    ext.write_text("basicConstraints=critical,CA:FALSE\n"
                   "keyUsage=critical,digitalSignature\n"
                   "extendedKeyUsage=serverAuth,clientAuth\n"
                   f"subjectAltName={','.join(names)}\n")
    _openssl("x509", "-req", "-in", csr, "-CA", ca.cert, "-CAkey", ca.key, "-CAcreateserial",
             "-days", DAYS, "-extfile", ext, "-out", leaf.cert)
    return leaf
