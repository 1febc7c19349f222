"""The grading cluster under mutual TLS, on loopback: a TLS cluster grades a small batch; a
client whose certificate the cluster's CA did not sign, a wrong service, non-Dask bytes and
plain tcp:// off loopback are each one line and exit code 2, within the connect timeout."""

from __future__ import annotations

import faulthandler
import http.server
import socketserver
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from helpers import assert_one_line_error, run_cli
from homework.variants import Variant, make_variant
from test_batch_homework import OPTIONS

from compare.batch import BatchError, EngineConfig
from compare.batch.engine import LOOPBACK_ANY_PORT
from compare.batch.security import TlsFiles, check_address, is_loopback, tls_files

HANG_GUARD = 300.0
"""Seconds after which a hung cluster test dumps its threads and exits."""


def _openssl(*args: object) -> None:
    subprocess.run(["openssl", *map(str, args)], check=True, capture_output=True)


def _authority(folder: Path, name: str) -> tuple[Path, Path]:
    """A self-signed CA: (certificate, key)."""
    cert, key = folder / f"{name}-ca.pem", folder / f"{name}-ca.key"
    _openssl(
        "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", key, "-out", cert,
        "-days", 1, "-subj", f"/CN=slam-xcheck test CA {name}",
    )  # fmt: skip
    return cert, key


def _signed(folder: Path, name: str, ca: tuple[Path, Path]) -> tuple[Path, Path]:
    """A certificate for 127.0.0.1 signed by ``ca``: (certificate, key)."""
    csr, cert, key = folder / f"{name}.csr", folder / f"{name}.pem", folder / f"{name}.key"
    _openssl(
        "req",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-keyout",
        key,
        "-out",
        csr,
        "-subj",
        "/CN=127.0.0.1",
    )
    ext = folder / f"{name}.ext"
    ext.write_text("subjectAltName=IP:127.0.0.1\n")
    _openssl(
        "x509", "-req", "-in", csr, "-CA", ca[0], "-CAkey", ca[1], "-CAcreateserial",
        "-out", cert, "-days", 1, "-extfile", ext,
    )  # fmt: skip
    return cert, key


@pytest.fixture(scope="module")
def certificates(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The cluster's CA, a node certificate (scheduler and workers), a client certificate,
    and a rogue CA with a client certificate it signed."""
    folder = tmp_path_factory.mktemp("tls")
    ca = _authority(folder, "class")
    rogue = _authority(folder, "rogue")
    node, client, stranger = (
        _signed(folder, "node", ca),
        _signed(folder, "client", ca),
        _signed(folder, "stranger", rogue),
    )
    return {
        "ca": ca[0],
        "node": node[0],
        "node_key": node[1],
        "client": client[0],
        "client_key": client[1],
        "rogue_ca": rogue[0],
        "stranger": stranger[0],
        "stranger_key": stranger[1],
    }


@pytest.fixture(scope="module")
def tls_cluster(certificates: dict[str, Path]) -> Iterator[str]:
    """A one-worker TLS cluster on 127.0.0.1 requiring client certificates; its address."""
    from distributed import LocalCluster
    from distributed.security import Security

    node = {"cert": str(certificates["node"]), "key": str(certificates["node_key"])}
    security = Security(
        tls_ca_file=str(certificates["ca"]),
        tls_scheduler_cert=node["cert"],
        tls_scheduler_key=node["key"],
        tls_worker_cert=node["cert"],
        tls_worker_key=node["key"],
        tls_client_cert=str(certificates["client"]),
        tls_client_key=str(certificates["client_key"]),
        require_encryption=True,
    )
    faulthandler.dump_traceback_later(HANG_GUARD, exit=True)
    with LocalCluster(
        n_workers=1,
        threads_per_worker=1,
        protocol="tls",
        host="127.0.0.1",
        security=security,
        dashboard_address=None,
        scheduler_kwargs={"dashboard_address": LOOPBACK_ANY_PORT},
        worker_dashboard_address=LOOPBACK_ANY_PORT,
    ) as cluster:
        yield cluster.scheduler_address
    faulthandler.cancel_dump_traceback_later()


def _submissions(root: Path) -> Path:
    make_variant(Variant((), ("linear",)), root / "subs" / "a1")
    return root / "subs"


@pytest.mark.slow
def test_tls_cluster_grades_a_small_batch(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    tls_cluster: str,
    certificates: dict[str, Path],
) -> None:
    assert tls_cluster.startswith("tls://127.0.0.1:")
    out = tmp_path / "out"
    code, stdout, err = run_cli(
        capsys, "homework", "--batch", _submissions(tmp_path), "--report", out,
        "--scheduler", tls_cluster, "--tls-ca-file", certificates["ca"],
        "--tls-cert", certificates["client"], "--tls-key", certificates["client_key"],
        *OPTIONS,
    )  # fmt: skip
    print(stdout, err)
    assert code == 0, stdout + err
    assert "a1" in stdout
    assert "pass" in stdout
    assert (out / "gradebook.csv").is_file()
    assert tls_cluster in (out / "gradebook.json").read_text()


@pytest.mark.slow
def test_a_client_the_ca_did_not_sign_is_refused_in_one_line(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    tls_cluster: str,
    certificates: dict[str, Path],
) -> None:
    start = time.perf_counter()
    code, _, err = run_cli(
        capsys, "homework", "--batch", _submissions(tmp_path), "--report", tmp_path / "out",
        "--scheduler", tls_cluster, "--tls-ca-file", certificates["rogue_ca"],
        "--tls-cert", certificates["stranger"], "--tls-key", certificates["stranger_key"],
        "--connect-timeout", 5, *OPTIONS,
    )  # fmt: skip
    seconds = time.perf_counter() - start
    print(err)
    assert_one_line_error(code, err, f"cannot reach a Dask scheduler at {tls_cluster}")
    assert seconds < 30, f"took {seconds:.1f} s"


class _QuietHttp(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: object) -> None:
        """No request log on stderr (the test reads stderr)."""


@pytest.fixture
def http_port() -> Iterator[int]:
    """``python -m http.server`` on 127.0.0.1: the wrong service."""
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), _QuietHttp)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield server.server_address[1]
    server.shutdown()
    server.server_close()


class _Garbage(socketserver.BaseRequestHandler):
    def handle(self) -> None:
        self.request.sendall(b"\xff" * 64 + b"not a dask frame\r\n")  # a huge "frame length"
        time.sleep(0.5)


@pytest.fixture
def garbage_port() -> Iterator[int]:
    """A loopback server that answers any connection with bytes Dask reads as a frame of
    exbibytes (the symptom: MemoryError and a traceback)."""
    server = socketserver.ThreadingTCPServer(("127.0.0.1", 0), _Garbage)
    server.daemon_threads = True
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield server.server_address[1]
    server.shutdown()
    server.server_close()


@pytest.mark.parametrize("service", ["http_port", "garbage_port"])
def test_a_service_that_is_not_dask_is_one_line_within_the_timeout(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], request: pytest.FixtureRequest, service: str
) -> None:
    port = request.getfixturevalue(service)
    start = time.perf_counter()
    code, _, err = run_cli(
        capsys, "homework", "--batch", _submissions(tmp_path), "--report", tmp_path / "out",
        "--scheduler", f"tcp://127.0.0.1:{port}", "--connect-timeout", 3, *OPTIONS,
    )  # fmt: skip
    seconds = time.perf_counter() - start
    print(err)
    assert_one_line_error(code, err, f"cannot reach a Dask scheduler at tcp://127.0.0.1:{port}")
    assert seconds < 20, f"took {seconds:.1f} s"


def test_plain_tcp_off_loopback_is_refused_unless_insecure() -> None:
    with pytest.raises(BatchError, match=r"plain tcp:// to 10\.0\.0\.1 is refused.*--insecure"):
        EngineConfig(scheduler="tcp://10.0.0.1:8786")
    EngineConfig(scheduler="tcp://10.0.0.1:8786", insecure=True)  # the operator's choice
    EngineConfig(scheduler="tcp://127.0.0.1:8786")
    EngineConfig(scheduler="tcp://[::1]:8786")
    EngineConfig(scheduler="tcp://localhost:8786")


@pytest.mark.parametrize(
    ("address", "message"),
    [
        ("localhost:8786", "expected an address like tls://host:8786"),
        ("ws://10.0.0.1:8786", "protocol ws:// is not accepted"),
        ("tls://10.0.0.1:8786", "no client certificate for mutual TLS"),
    ],
)
def test_scheduler_addresses_refused_before_connecting(address: str, message: str) -> None:
    with pytest.raises(BatchError, match=message):
        check_address(address, tls=None, insecure=False)


def test_tls_options_need_a_tls_address_and_existing_files(tmp_path: Path) -> None:
    pem = tmp_path / "x.pem"
    pem.write_text("")
    files = TlsFiles(pem, pem)
    with pytest.raises(BatchError, match="--tls-\\* need a tls:// address"):
        check_address("tcp://127.0.0.1:8786", tls=files, insecure=False)
    check_address("tls://10.0.0.1:8786", tls=files, insecure=False)
    with pytest.raises(BatchError, match="needs both --tls-ca-file"):
        tls_files(None, pem, None)
    with pytest.raises(BatchError, match=r"--tls-key .*missing\.pem: no such file"):
        tls_files(pem, pem, tmp_path / "missing.pem")
    assert tls_files(None, None, None) is None


def test_loopback_is_judged_without_resolving_names() -> None:
    assert is_loopback("127.0.0.1")
    assert is_loopback("127.8.9.10")
    assert is_loopback("::1")
    assert not is_loopback("10.0.0.1")
    assert not is_loopback("grader.example.edu")
