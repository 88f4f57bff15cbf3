"""Integration test of the Flower deployment, on loopback, bounded in time.

Starts a TLS SuperLink with SuperNode authentication, registers two sites' keys, starts
their SuperNodes (an OCT and an IVUS site, tiny networks), runs two rounds (FedAvg, then
PartialFed), and checks:

(a) the global model after the FedAvg round equals the sample-weighted mean of what the two
    sites returned, computed by the Rust aggregation (``fed-client aggregate``);
(b) in the PartialFed round each site started from exactly the backbone (and BatchNorm
    statistics) it trained itself, and neither sent one;
(c) a SuperNode whose key is not registered is refused.

Usage: python integration.py FED_CLIENT_BINARY [--small]  (flwr 1.42.0 on PATH)

``--small`` runs the same two rounds with the small ACE-Net (256 x 256) and realistic site
sizes, and prints the time of each round (the issue's "under 2 minutes" target).
"""

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

APP = Path(__file__).resolve().parents[1]
DEADLINE = time.monotonic() + 540  # the whole test, whatever happens


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def make_certs(d: Path) -> None:
    """A CA and a server certificate for 127.0.0.1 / localhost, and three EC node keys."""
    import datetime
    import ipaddress

    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    now = datetime.datetime.now(datetime.timezone.utc)
    ca_key = ec.generate_private_key(ec.SECP384R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "acenet-fl test CA")])
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name)
          .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
          .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=1))
          .add_extension(x509.BasicConstraints(ca=True, path_length=None), critical=True)
          .sign(ca_key, hashes.SHA256()))
    key = ec.generate_private_key(ec.SECP384R1())
    cert = (x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "127.0.0.1")]))
            .issuer_name(ca_name).public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5)).not_valid_after(now + datetime.timedelta(days=1))
            .add_extension(x509.SubjectAlternativeName([x509.DNSName("localhost"),
                                                        x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]),
                           critical=False)
            .sign(ca_key, hashes.SHA256()))
    pem = serialization.Encoding.PEM
    (d / "ca.crt").write_bytes(ca.public_bytes(pem))
    (d / "server.pem").write_bytes(cert.public_bytes(pem))
    (d / "server.key").write_bytes(key.private_bytes(pem, serialization.PrivateFormat.TraditionalOpenSSL,
                                                     serialization.NoEncryption()))
    for who in ("oct", "ivus", "intruder"):
        k = ec.generate_private_key(ec.SECP384R1())
        (d / who).write_bytes(k.private_bytes(pem, serialization.PrivateFormat.OpenSSH, serialization.NoEncryption()))
        (d / f"{who}.pub").write_bytes(k.public_key().public_bytes(serialization.Encoding.OpenSSH,
                                                                  serialization.PublicFormat.OpenSSH))


class Procs:
    def __init__(self, logs: Path):
        self.logs = logs
        self.procs: list[tuple[str, subprocess.Popen]] = []

    def start(self, name: str, cmd: list[str], env: dict) -> subprocess.Popen:
        log = open(self.logs / f"{name}.log", "w")
        p = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, env=env, start_new_session=True)
        self.procs.append((name, p))
        return p

    def stop(self) -> None:
        for _, p in self.procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for _, p in self.procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)


def run(cmd: list[str], env: dict, timeout: float, check: bool = True) -> subprocess.CompletedProcess:
    timeout = min(timeout, DEADLINE - time.monotonic())
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
    if check and r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}")
    return r


def wait_port(port: int, proc: subprocess.Popen, what: str, seconds: float = 60) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise RuntimeError(f"{what} exited with {proc.returncode}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.3)
    raise RuntimeError(f"{what} did not open port {port} in {seconds} s")


def main() -> int:
    fed_client = str(Path(sys.argv[1]).resolve())
    small = "--small" in sys.argv[2:]
    tmp = Path(tempfile.mkdtemp(prefix="acenet-fl-"))
    certs, logs, home = tmp / "certs", tmp / "logs", tmp / "flwr-home"
    for d in (certs, logs, home):
        d.mkdir()
    make_certs(certs)
    port = free_port()
    env = dict(os.environ, FLWR_HOME=str(home), PYTHONUNBUFFERED="1")
    (home / "config.toml").write_text(
        f'[superlink]\ndefault = "ci"\n\n[superlink.ci]\naddress = "127.0.0.1:{port}"\n'
        f'root-certificates = "{certs / "ca.crt"}"\n')
    procs = Procs(logs)
    failures = []
    try:
        link = procs.start("superlink", [
            "flower-superlink", "--host", "127.0.0.1", "--port", str(port),
            "--ssl-ca-certfile", str(certs / "ca.crt"), "--ssl-certfile", str(certs / "server.pem"),
            "--ssl-keyfile", str(certs / "server.key"), "--enable-supernode-auth",
            "--disable-runtime-dependency-installation"], env)
        wait_port(port, link, "flower-superlink")
        for who in ("oct", "ivus"):
            run(["flwr", "supernode", "register", str(certs / f"{who}.pub"), "ci"], env, 60)
        # Unequal, so a plain mean would fail check (a).
        sizes = {"oct": 96, "ivus": 64} if small else {"oct": 16, "ivus": 8}
        for i, who in enumerate(("oct", "ivus")):
            site = tmp / "sites" / who
            site.mkdir(parents=True)
            node_cfg = (f'site-dir="{site}" task="{who}" fed-client="{fed_client}" tiny="{str(not small).lower()}" '
                        f'seed={i + 1} train-size={sizes[who]} test-size={24 if small else 4} batch=8')
            procs.start(f"supernode-{who}", [
                "flower-supernode", "--superlink", f"127.0.0.1:{port}",
                "--root-certificates", str(certs / "ca.crt"),
                "--auth-supernode-private-key", str(certs / who),
                "--port", str(free_port()), "--node-config", node_cfg], env)
        intruder = procs.start("supernode-intruder", [
            "flower-supernode", "--superlink", f"127.0.0.1:{port}", "--root-certificates", str(certs / "ca.crt"),
            "--auth-supernode-private-key", str(certs / "intruder"), "--port", str(free_port()),
            "--max-retries", "3", "--max-wait-time", "30",
            "--node-config", f'site-dir="{tmp / "sites" / "intruder"}" task="oct"'], env)

        out = tmp / "server-out"
        t0 = time.monotonic()
        r = run(["flwr", "run", str(APP), "ci", "--stream", "--run-config",
                 f"num-server-rounds=2 pretrain-rounds=1 strategy='partial' tiny={str(not small).lower()} "
                 f"out-dir='{out}' fed-client='{fed_client}' local-epochs={1 if small else 2} round-timeout=240"],
                env, 420, check=False)
        (logs / "flwr-run.log").write_text(r.stdout + r.stderr)
        print(f"flwr run: exit {r.returncode} after {time.monotonic() - t0:.1f} s")
        if r.returncode != 0 or not (out / "global" / "r2" / "index.json").exists():
            raise RuntimeError("the run did not complete two rounds; see logs/flwr-run.log")

        stamps = [(out / "global" / f"r{k}" / "index.json").stat().st_mtime for k in range(3)]
        print("round times (global model written r0 -> r1 -> r2): "
              + ", ".join(f"{b - a:.1f} s" for a, b in zip(stamps, stamps[1:])))
        site = {w: tmp / "sites" / w / "rounds" for w in ("oct", "ivus")}
        # (a) FedAvg round = the Rust sample-weighted mean of the returned updates.
        for w in site:
            n = json.loads((site[w] / "train-r1" / "returned" / "update.json").read_text())["num-examples"]
            assert n == sizes[w], (w, n)
        def rust_mean_matches(rnd: int) -> tuple[bool, str]:
            """Flower's global model of round `rnd` vs the Rust weighted mean of the updates."""
            ref = tmp / f"ref-r{rnd}"
            ups = [x for w in site for x in ("--update", f"{site[w] / f'train-r{rnd}' / 'returned'}:{sizes[w]}")]
            part = "all" if rnd == 1 else "shared"
            run([fed_client, "aggregate", "--global", str(out / "global" / f"r{rnd - 1}"), "--part", part,
                 *ups, "--out", str(ref)], env, 60)
            c = run([fed_client, "compare", str(out / "global" / f"r{rnd}"), str(ref), "--tolerance", "1e-5"], env,
                    60, check=False)
            return c.returncode == 0, c.stdout.strip()

        ok, msg = rust_mean_matches(1)
        print("(a) Flower FedAvg vs Rust aggregate:", msg)
        if not ok:
            failures.append("(a) the FedAvg global model is not the sample-weighted mean")
        same = run([fed_client, "compare", str(out / "global" / "r1"),
                    str(site["oct"] / "train-r1" / "returned"), "--tolerance", "1e-5"], env, 60, check=False)
        if same.returncode == 0:
            failures.append("(a) is vacuous: the global model equals one site's update")
        # ... and the PartialFed round's global model is the mean of the shared tensors sent.
        ok, msg = rust_mean_matches(2)
        print("(a) PartialFed round, shared tensors:", msg)
        if not ok:
            failures.append("(a) the PartialFed global model is not the mean of the shared tensors")

        # (b) PartialFed keeps each site's backbone exactly as that site trained it.
        for w in site:
            b = run([fed_client, "compare", str(site[w] / "train-r2" / "start"),
                     str(site[w] / "train-r1" / "returned"), "--part", "local", "--tolerance", "0"], env, 60,
                    check=False)
            print(f"(b) {w}: backbone at the start of round 2 vs its own round-1 backbone:", b.stdout.strip())
            if b.returncode != 0:
                failures.append(f"(b) {w}'s backbone was changed by the PartialFed round")
            g = run([fed_client, "compare", str(site[w] / "train-r2" / "start"), str(out / "global" / "r1"),
                     "--part", "local", "--tolerance", "0"], env, 60, check=False)
            if g.returncode == 0:
                failures.append(f"(b) is vacuous for {w}: its backbone equals the global one")
            sent = json.loads((site[w] / "train-r2" / "returned" / "index.json").read_text())["tensors"]
            leaked = [t["name"] for t in sent if t["name"].startswith("backbone.") or "running_" in t["name"]]
            if leaked or not sent:
                failures.append(f"(b) {w} sent backbone tensors in a PartialFed round: {leaked[:3]}")
        glob2 = json.loads((out / "global" / "r2" / "index.json").read_text())["tensors"]
        if any(t["name"].startswith("backbone.") or "running_" in t["name"] for t in glob2):
            failures.append("(b) the server averaged backbone tensors in a PartialFed round")

        # (c) The unregistered node is refused.
        try:
            intruder.wait(timeout=max(1.0, min(60.0, DEADLINE - time.monotonic())))
        except subprocess.TimeoutExpired:
            pass
        ilog = (logs / "supernode-intruder.log").read_text()
        nodes = run(["flwr", "supernode", "list", "ci", "--format", "json"], env, 60, check=False)
        (logs / "supernode-list.json").write_text(nodes.stdout + nodes.stderr)
        intruder_ran = (tmp / "sites" / "intruder").exists()
        activation_refused = "Failed to activate SuperNode" in ilog
        try:
            listed = len(json.loads(nodes.stdout)["nodes"])
        except (ValueError, KeyError):
            listed = -1
        print(f"(c) unregistered node: exit {intruder.poll()}, activation refused: {activation_refused}, "
              f"took part: {intruder_ran}; nodes known to the SuperLink: {listed}")
        if intruder.poll() in (None, 0) or not activation_refused or intruder_ran or listed != 2:
            failures.append("(c) a node with an unregistered key was not refused")
    except Exception as e:  # noqa: BLE001 - report and fail
        failures.append(f"error: {e}")
    finally:
        procs.stop()
    if failures:
        print("FAILED:\n  " + "\n  ".join(failures))
        for f in sorted(logs.glob("*.log")):
            print(f"--- {f.name} (last 40 lines)")
            print("\n".join(f.read_text().splitlines()[-40:]))
        print(f"(kept {tmp})")
        return 1
    print("Flower integration test passed")
    if os.environ.get("ACENET_FL_KEEP"):
        print(f"(kept {tmp})")
    else:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
