"""`rediss://` URLs: the store over TLS, against Debian's redis-server (built with TLS) where present."""

from __future__ import annotations

import shutil
import socket
import subprocess
import time

import pytest

from orchestrator.batch import create_batch
from orchestrator.fakes import fake_specs
from orchestrator.store import Store, StoreError
from plugins import Registry

pytestmark = pytest.mark.skipif(not (shutil.which("redis-server") and shutil.which("openssl")),
                                reason="needs redis-server and openssl")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def tls_server(tmp_path):
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", str(key),
                    "-out", str(cert), "-days", "1", "-subj", "/CN=127.0.0.1",
                    "-addext", "subjectAltName=IP:127.0.0.1"], check=True, capture_output=True)
    port = _free_port()
    proc = subprocess.Popen(
        ["redis-server", "--port", "0", "--tls-port", str(port), "--bind", "127.0.0.1",
         "--tls-cert-file", str(cert), "--tls-key-file", str(key), "--tls-ca-cert-file", str(cert),
         "--tls-auth-clients", "no", "--requirepass", "tls-pw", "--save", "", "--appendonly", "no",
         "--dir", str(tmp_path)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        for _ in range(100):
            with socket.socket() as s:
                if s.connect_ex(("127.0.0.1", port)) == 0:
                    break
            time.sleep(0.05)
        yield port, cert
    finally:
        proc.terminate()
        proc.wait(timeout=5)


def test_rediss_url_with_password(tls_server):
    port, cert = tls_server
    store = Store.connect(f"rediss://:tls-pw@127.0.0.1:{port}/0?ssl_ca_certs={cert}")
    batch = create_batch(store, Registry(), fake_specs(2), {})
    assert store.episode_ids(batch) == ["e000", "e001"]


def test_plain_client_against_tls_port_is_a_clear_error(tls_server):
    port, _ = tls_server
    with pytest.raises(StoreError, match="cannot reach Redis|Redis at"):
        Store.connect(f"redis://:tls-pw@127.0.0.1:{port}/0", retry_s=0.2)
