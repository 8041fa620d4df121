"""Sweeps over a network, encrypted: Dask's TLS with a CA made here, on loopback; the local cluster on loopback."""
import json
import shutil
import subprocess

import pytest

from helpers import PAPER
from hsi_cosim.cli import main


def make_ca(folder):
    """A self-signed CA and one certificate it signed for 127.0.0.1 (openssl), as PEM files."""
    openssl = shutil.which("openssl")
    assert openssl, "the TLS test needs openssl"

    def run(*args):
        subprocess.run([openssl, *args], cwd=folder, check=True, capture_output=True)

    run("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem", "-days", "1",
        "-subj", "/CN=hsi-cosim test CA")
    run("req", "-newkey", "rsa:2048", "-nodes", "-keyout", "node.key", "-out", "node.csr", "-subj", "/CN=127.0.0.1")
    (folder / "san.cnf").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n")
    run("x509", "-req", "-in", "node.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial", "-out",
        "node.pem", "-days", "1", "-extfile", "san.cnf")
    return folder / "ca.pem", folder / "node.pem", folder / "node.key"


def small_sweep(tmp_path):
    spec = tmp_path / "small.json"
    spec.write_text(json.dumps({"name": "small", "base": str(PAPER),
                                "set": {"experiment.stop_time": 0.2},
                                "cases": [{"delay_l2r.T": 0.1}, {"delay_l2r.T": 0.2}]}))
    return spec


def test_a_sweep_runs_on_a_tls_scheduler_with_the_files_given(tmp_path, fmu_dir):
    import dask
    from distributed import LocalCluster
    from distributed.security import Security

    ca, cert, key = make_ca(tmp_path)
    files = dict(tls_ca_file=str(ca), require_encryption=True,
                 **{f"tls_{role}_{kind}": str(path) for role in ("scheduler", "worker", "client")
                    for kind, path in (("cert", cert), ("key", key))})
    with dask.config.set({"temporary-directory": str(tmp_path / "dask")}), \
            LocalCluster(n_workers=1, threads_per_worker=1, processes=True, protocol="tls", host="127.0.0.1",
                         security=Security(**files), dashboard_address=None) as cluster:
        address = cluster.scheduler_address
        assert address.startswith("tls://127.0.0.1:")
        out = tmp_path / "out"
        status = main(["--fmu-dir", str(fmu_dir), "sweep", str(small_sweep(tmp_path)), "--scheduler", address,
                       "--tls-ca-file", str(ca), "--tls-cert", str(cert), "--tls-key", str(key), "--out", str(out),
                       "--quiet"])
    meta = json.loads((out / "sweep.json").read_text())
    assert status == 0 and meta["cases"] == 2 and meta["failed"] == 0 and meta["scheduler"] == address


def test_a_tls_scheduler_without_certificates_is_refused_in_one_line(tmp_path, capsys):
    import dask

    out = tmp_path / "out"
    with dask.config.set({"distributed.comm.tls.ca-file": None, "distributed.comm.tls.client.cert": None}):
        status = main(["sweep", str(small_sweep(tmp_path)), "--scheduler", "tls://127.0.0.1:1", "--out", str(out)])
    assert status == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--tls-ca-file" in err and "distributed.comm.tls" in err
    assert not out.exists()
    assert main(["sweep", str(small_sweep(tmp_path)), "--scheduler", "tls://127.0.0.1:1", "--tls-ca-file",
                 str(tmp_path / "missing.pem"), "--tls-cert", str(tmp_path / "missing.pem")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_the_local_cluster_listens_on_loopback_only(tmp_path, fmu_dir):
    out = tmp_path / "out"
    assert main(["--fmu-dir", str(fmu_dir), "sweep", str(small_sweep(tmp_path)), "--workers", "1", "--out", str(out),
                 "--quiet"]) == 0
    assert json.loads((out / "sweep.json").read_text())["scheduler"].startswith("tcp://127.0.0.1:")


@pytest.mark.parametrize("option", ["--tls-ca-file", "--tls-cert"])
def test_tls_files_without_a_tls_scheduler_are_refused(tmp_path, option, capsys):
    assert main(["sweep", str(small_sweep(tmp_path)), option, str(tmp_path)]) == 2
    assert "need a tls:// scheduler" in capsys.readouterr().err


def test_a_scheduler_that_does_not_answer_is_refused_within_seconds(tmp_path, fmu_dir, capsys):
    import socket
    import time

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "out"
    t0 = time.perf_counter()
    status = main(["--fmu-dir", str(fmu_dir), "sweep", str(small_sweep(tmp_path)), "--scheduler",
                   f"tcp://127.0.0.1:{port}", "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert status == 2 and len(err.splitlines()) == 1 and f"tcp://127.0.0.1:{port}" in err
    assert "no Dask scheduler answered within 5 s" in err and not out.exists()
    assert time.perf_counter() - t0 < 60
