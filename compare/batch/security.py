"""Who may reach the grading cluster: the scheduler address policy and mutual TLS.

A Dask scheduler runs whatever pickled function a client sends it, on every worker and
outside the student sandbox, so reaching its port is running code as the grader. Hence::

    tls://host:port     mutual TLS: the client shows a certificate the cluster's CA signed
                        (--tls-ca-file, --tls-cert, --tls-key, or Dask's own
                        distributed.comm.tls.* configuration) and checks the scheduler's
    tcp://127.0.0.1:p   plain, on loopback only (nothing off this machine can connect)
    tcp://other:p       refused, unless --insecure (a network where everyone is trusted)

Anything else (another protocol, a malformed address) is refused before connecting. The
recipe for the certificates and the cluster is docs/cluster-tls.md.
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import BatchError

PROTOCOLS = ("tls", "tcp")
"""The scheduler protocols accepted: TLS anywhere, plain TCP on loopback."""

_DASK_TLS_KEYS = ("distributed.comm.tls.ca-file", "distributed.comm.tls.client.cert")
"""Dask configuration entries that, both set, stand in for --tls-ca-file and --tls-cert."""


@dataclass(frozen=True)
class TlsFiles:
    """The client's side of mutual TLS (PEM files)."""

    ca_file: Path
    """The CA certificate that signed the scheduler's and workers' certificates: the
    client trusts a scheduler only if its certificate chains to this."""
    cert: Path
    """This client's certificate, signed by the same CA (the scheduler refuses others)."""
    key: Path | None = None
    """Its private key; None when `cert` holds the key too."""

    def files(self) -> dict[str, Path]:
        """Option name -> file, for messages."""
        named = {"--tls-ca-file": self.ca_file, "--tls-cert": self.cert}
        return named if self.key is None else {**named, "--tls-key": self.key}


def tls_files(ca_file: Path | None, cert: Path | None, key: Path | None) -> TlsFiles | None:
    """The `TlsFiles` of the three options, None when none is given.

    Raises
    ------
    BatchError
        Some but not the CA and the certificate, or a file that does not exist.
    """
    if ca_file is None and cert is None and key is None:
        return None
    if ca_file is None or cert is None:
        raise BatchError(
            "mutual TLS needs both --tls-ca-file (the cluster's CA) and --tls-cert (this "
            "client's certificate; --tls-key if the key is a separate file)"
        )
    files = TlsFiles(Path(ca_file), Path(cert), None if key is None else Path(key))
    for option, path in files.files().items():
        if not path.is_file():
            raise BatchError(f"{option} {path}: no such file")
    return files


def host_of(address: str) -> str:
    """The host of ``protocol://host:port`` (``[v6]`` brackets removed)."""
    rest = address.partition("://")[2]
    if rest.startswith("["):
        return rest[1 : rest.find("]")]
    return rest.rsplit(":", 1)[0] if ":" in rest else rest


def is_loopback(host: str) -> bool:
    """Whether ``host`` is this machine's loopback (``localhost``, 127.0.0.0/8, ``::1``);
    names are not resolved."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_address(address: str, *, tls: TlsFiles | None, insecure: bool) -> None:
    """Refuse a scheduler address the policy of this module does not allow.

    Raises
    ------
    BatchError
        One line with the reason and what to do instead.
    """
    scheme, sep, rest = address.partition("://")
    if not sep or not rest or not host_of(address):
        raise BatchError(f"--scheduler {address!r}: expected an address like tls://host:8786")
    if scheme not in PROTOCOLS:
        raise BatchError(
            f"--scheduler {address}: protocol {scheme}:// is not accepted; use tls:// "
            "(mutual TLS, docs/cluster-tls.md), or tcp:// on loopback"
        )
    host = host_of(address)
    if scheme == "tcp":
        if tls is not None:
            raise BatchError(f"--scheduler {address}: --tls-* need a tls:// address")
        if not is_loopback(host) and not insecure:
            raise BatchError(
                f"--scheduler {address}: plain tcp:// to {host} is refused: a Dask scheduler "
                "runs any code a client sends, so anyone who reaches that port runs code as "
                "you on every worker; use tls:// with --tls-ca-file/--tls-cert/--tls-key "
                "(docs/cluster-tls.md), or --insecure on a network where everyone is trusted"
            )
        return
    if tls is None and not _dask_tls_configured():
        raise BatchError(
            f"--scheduler {address}: no client certificate for mutual TLS: give "
            "--tls-ca-file, --tls-cert and --tls-key, or set distributed.comm.tls.ca-file "
            "and distributed.comm.tls.client.cert (and .key) in Dask's configuration"
        )


def client_security(address: str, tls: TlsFiles | None) -> Any:
    """The `distributed.security.Security` of a client of ``address``: None for tcp://;
    for tls:// the given files (encryption required), else Dask's configuration."""
    if not address.startswith("tls://"):
        return None
    from distributed.security import Security

    if tls is None:
        return Security(require_encryption=True)  # reads distributed.comm.tls.*
    return Security(
        tls_ca_file=str(tls.ca_file),
        tls_client_cert=str(tls.cert),
        tls_client_key=None if tls.key is None else str(tls.key),
        require_encryption=True,
    )


def _dask_tls_configured() -> bool:
    import dask

    return all(dask.config.get(key, None) for key in _DASK_TLS_KEYS)


async def _identity(address: str, security: Any, timeout: float) -> Any:
    from distributed.comm import connect

    args = {} if security is None else security.get_connection_args("client")
    comm = await connect(address, timeout=timeout, **args)
    try:
        await comm.write({"op": "identity"})
        return await comm.read()
    finally:
        comm.abort()


def probe_scheduler(address: str, security: Any, timeout: float) -> None:
    """Ask ``address`` who it is, the whole exchange bounded by ``timeout`` seconds, before
    any client is made: a wrong service (an HTTP server), non-Dask bytes (read as a frame of
    exbibytes) or a TLS mismatch end here in one line instead of a hang or a traceback.

    Raises
    ------
    BatchError
        No answer within ``timeout``, a failed handshake, or an answer that is not a Dask
        scheduler's.
    """
    import asyncio

    hint = (
        "is it running, is this its address and protocol, and does it trust this client's "
        "certificate (--tls-ca-file, --tls-cert, --tls-key)?"
    )
    try:
        reply = asyncio.run(asyncio.wait_for(_identity(address, security, timeout), timeout))
    except Exception as exc:  # a foreign peer makes Dask fail in any way: one line here
        text = " ".join(str(exc).split())[:160]
        reason = f"{type(exc).__name__}: {text}" if text else type(exc).__name__
        raise BatchError(
            f"cannot reach a Dask scheduler at {address} within {timeout:g} s ({reason}): {hint}"
        ) from None
    kind = reply.get("type") if isinstance(reply, dict) else None
    if kind != "Scheduler":
        raise BatchError(
            f"cannot reach a Dask scheduler at {address}: it answers, but as "
            f"{kind or 'something else'}, not a Dask scheduler: {hint}"
        )
