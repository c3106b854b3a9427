"""tether-deploy over real OpenSSH: Debian's sshd in network namespaces (netlab.py).

Every host of the hosts file is a namespace running its own `sshd` (host key,
configuration and authorized key made by the test, listening on the namespace's
address only); `deploy/tether-deploy` runs in another namespace and reaches them
with the real `ssh` client, unchanged: its transport's argv goes to /usr/bin/ssh
as it would on a workstation. The client's configuration (the test's key, a
known_hosts file of the hosts' keys, StrictHostKeyChecking) is that namespace's
/etc/ssh/ssh_config, given by `ip netns exec`'s /etc/netns/NAME/ bind mounts, so
nothing of this machine's own ssh setup is read or changed.

Needs root, iproute2 and openssh-server/openssh-client (.ci/run installs them);
skipped with the reason elsewhere, failed under CI (netlab.require).
"""

from __future__ import annotations

import contextlib
import shutil
import subprocess
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import yaml

import netlab
from netlab import Lab
from proctools import in_ci, wait_until
from runkit import ROOT, assert_same_trajectory
from scenkit import paper

pytestmark = [pytest.mark.e2e, pytest.mark.slow]
DEPLOY = str(ROOT / "deploy" / "tether-deploy")
SSHD = "/usr/sbin/sshd"
HOSTS = ("hub", "sim", "e1", "e2")  # each runs an sshd; the deployer runs in "ctl"
PRIVSEP = Path("/run/sshd")  # Debian's sshd needs it; systemd makes it, a container may not


def _require_openssh() -> None:
    missing = [p for p in (SSHD, shutil.which("ssh"), shutil.which("ssh-keygen")) if not p
               or not Path(p).exists()]
    if not missing:
        return
    reason = "openssh-server and openssh-client are not installed (apt-get install -y " \
             "openssh-server openssh-client)"
    if in_ci():
        pytest.fail(f"CI must have OpenSSH: {reason}", pytrace=False)
    pytest.skip(reason)


def keygen(path: Path, comment: str) -> Path:
    subprocess.run(["ssh-keygen", "-q", "-t", "ed25519", "-N", "", "-C", comment, "-f",
                    str(path)], check=True, capture_output=True, timeout=30)
    return path


@dataclass
class SshLab:
    """The namespaces, an sshd in each host's, and the deployer's ssh configuration."""

    lab: Lab
    tmp: Path
    client_key: Path = field(init=False)
    sshd: dict[str, subprocess.Popen[bytes]] = field(default_factory=dict)
    etc: Path | None = None  # /etc/netns/<ctl namespace>, removed by close
    made_privsep: bool = False

    def __post_init__(self) -> None:
        self.client_key = keygen(self.tmp / "client_key", "tether-deploy test client")

    def serve(self, host: str, authorized: Path) -> None:
        """sshd on ``host``'s address, port 22, taking only the keys in ``authorized``."""
        address = self.lab.addresses[host]
        key = keygen(self.tmp / f"{host}_host_key", f"{host} host key")
        config = self.tmp / f"sshd_{host}.conf"
        config.write_text("\n".join([
            f"ListenAddress {address}:22",
            f"HostKey {key}",
            f"PidFile {self.tmp / f'sshd_{host}.pid'}",
            f"AuthorizedKeysFile {authorized}",
            "AuthenticationMethods publickey",
            "PermitRootLogin prohibit-password",
            "PasswordAuthentication no",
            "KbdInteractiveAuthentication no",
            "UsePAM no",
            "StrictModes no",  # the keys live under /tmp, which is world-writable
            "PrintMotd no",
            "LogLevel VERBOSE",
            "",
        ]))
        if not PRIVSEP.is_dir():
            PRIVSEP.mkdir(mode=0o755)
            self.made_privsep = True
        log = self.tmp / f"sshd_{host}.log"
        self.sshd[host] = self.lab.start(host, [SSHD, "-D", "-e", "-f", str(config)], log)
        wait_until(lambda: "Server listening" in log.read_text() or
                   self.sshd[host].poll() is not None, 30, f"sshd on {host}")
        assert self.sshd[host].poll() is None, log.read_text()
        with (self.tmp / "known_hosts").open("a") as known:
            known.write(f"{address} {(key.with_suffix('.pub')).read_text()}")

    def configure_client(self, role: str) -> None:
        """``role``'s namespace sees an /etc/ssh/ssh_config for this lab (and only it)."""
        self.etc = Path("/etc/netns") / self.lab.namespaces[role]
        (self.etc / "ssh").mkdir(parents=True)
        (self.etc / "ssh" / "ssh_config").write_text("\n".join([
            "Host *",
            "    User root",
            f"    IdentityFile {self.client_key}",
            "    IdentitiesOnly yes",
            "    IdentityAgent none",
            f"    UserKnownHostsFile {self.tmp / 'known_hosts'}",
            "    GlobalKnownHostsFile /dev/null",
            "    StrictHostKeyChecking yes",
            "    UpdateHostKeys no",
            "    LogLevel ERROR",
            "",
        ]))

    def ssh(self, host: str, command: str) -> subprocess.CompletedProcess[str]:
        """``command`` on ``host`` through the real ssh client, from the ctl namespace."""
        return subprocess.run(self.lab.argv("ctl", "ssh", "-o", "BatchMode=yes",
                                            f"root@{self.lab.addresses[host]}", command),
                              capture_output=True, text=True, timeout=60)

    def others(self) -> dict[str, list[int]]:
        """Every process in each namespace that is not its sshd listener."""
        daemons = {p.pid for p in self.sshd.values()}
        return {role: [pid for pid in pids if pid not in daemons]
                for role, pids in self.lab.pids().items()}

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.lab.close()  # kills every sshd and whatever runs in the namespaces
        if self.etc is not None:
            shutil.rmtree(self.etc, ignore_errors=True)
            with contextlib.suppress(OSError):
                self.etc.parent.rmdir()  # /etc/netns, if nothing else uses it
        if self.made_privsep:
            with contextlib.suppress(OSError):
                PRIVSEP.rmdir()


@pytest.fixture
def ssh_lab(tmp_path: Path) -> Iterator[SshLab]:
    """Five namespaces (four hosts and the deployer's); cleaned up whatever happens."""
    netlab.require()
    _require_openssh()
    lab = Lab()
    keys = tmp_path / "keys"
    keys.mkdir()
    sl = SshLab(lab, keys)
    try:
        for role in (*HOSTS, "ctl"):
            lab.add(role)
        sl.configure_client("ctl")
        yield sl
    finally:
        sl.close()


def hosts_file(sl: SshLab, tmp_path: Path) -> Path:
    a = sl.lab.addresses
    doc = {
        "name": "sshlab",
        "log_dir": str(tmp_path / "hosts"),
        "startup_timeout": 60.0,
        "hosts": {h: {"ssh": f"root@{a[h]}"} for h in HOSTS},
        "router": {"host": "hub"},
        "world": {"host": "sim"},
        "recorder": {"host": "sim"},
        "agents": [{"host": "e1", "ids": ["r0", "r1"], "per_process": 2}, {"host": "e2"}],
    }
    path = tmp_path / "hosts.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def deploy(sl: SshLab, *args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run(sl.lab.argv("ctl", DEPLOY, *args), capture_output=True, text=True,
                          timeout=timeout)


def test_up_and_down_over_ssh(ssh_lab: SshLab, tmp_path: Path) -> None:
    authorized = tmp_path / "authorized_keys"
    authorized.write_text(ssh_lab.client_key.with_suffix(".pub").read_text())
    for host in HOSTS:
        ssh_lab.serve(host, authorized)
    probe = ssh_lab.ssh("e2", "echo ok from $(hostname -I)")
    assert probe.returncode == 0 and probe.stdout.startswith("ok from 198.18.0."), probe.stderr

    doc = paper("unicycle_rendezvous", 2.0, agents=4)
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(doc))
    hosts, out = hosts_file(ssh_lab, tmp_path), tmp_path / "run"
    up = deploy(ssh_lab, "up", str(hosts), str(tmp_path / "s.yaml"), "--out", str(out), "-q")
    assert up.returncode == 0, up.stdout + up.stderr
    assert_same_trajectory(out, doc)
    assert (out / "recording.rrd").stat().st_size > 1000
    for host in HOSTS:
        assert f"{host} (ssh root@{ssh_lab.lab.addresses[host]})" in up.stdout, up.stdout
    assert "router keeps running" in up.stdout
    # The services ran on their hosts: each started through its own sshd.
    for host, name in (("sim", "world"), ("e1", "host-r0-r1"), ("e2", "agent-r3")):
        assert (tmp_path / "hosts" / host / f"{name}.log").exists(), name
    sshd_log = (ssh_lab.tmp / "sshd_e2.log").read_text()
    assert "Accepted publickey for root" in sshd_log
    assert ssh_lab.others()["hub"], "the router should still run on hub"

    status = deploy(ssh_lab, "status", str(hosts), timeout=60)
    assert status.returncode == 0 and "router (pid" in status.stdout, status.stdout
    down = deploy(ssh_lab, "down", str(hosts), timeout=60)
    assert down.returncode == 0, down.stdout + down.stderr
    assert "hub: router stopped" in down.stdout
    # Nothing left behind: no process but each sshd, no pid file on any host.
    wait_until(lambda: not any(ssh_lab.others().values()), 15,
               "every namespace to hold only its sshd")
    assert not list((tmp_path / "hosts").rglob("*.pid"))
    status = deploy(ssh_lab, "status", str(hosts), timeout=60)
    assert status.stdout.count("nothing running") == len(HOSTS), status.stdout


def test_a_host_that_refuses_the_key_is_named_and_nothing_is_left_running(
        ssh_lab: SshLab, tmp_path: Path) -> None:
    good = tmp_path / "authorized_keys"
    good.write_text(ssh_lab.client_key.with_suffix(".pub").read_text())
    stranger = keygen(ssh_lab.tmp / "stranger", "someone else")
    wrong = tmp_path / "authorized_keys_e2"
    wrong.write_text(stranger.with_suffix(".pub").read_text())
    for host in HOSTS:
        ssh_lab.serve(host, wrong if host == "e2" else good)

    doc = paper("unicycle_rendezvous", 2.0, agents=4)
    (tmp_path / "s.yaml").write_text(yaml.safe_dump(doc))
    hosts = hosts_file(ssh_lab, tmp_path)
    up = deploy(ssh_lab, "up", str(hosts), str(tmp_path / "s.yaml"), "--out",
                str(tmp_path / "run"), "-q")
    assert up.returncode == 1, up.stdout + up.stderr
    e2 = ssh_lab.lab.addresses["e2"]
    assert f"tether-deploy: host e2: root@{e2}: Permission denied (publickey)" in up.stderr, \
        up.stderr
    assert f"via ssh root@{e2}, exit 255" in up.stderr
    assert "Traceback" not in up.stderr
    assert "Failed publickey" in (ssh_lab.tmp / "sshd_e2.log").read_text() or \
        "Connection closed by authenticating user root" in \
        (ssh_lab.tmp / "sshd_e2.log").read_text()
    # Nothing runs anywhere: not the router, not the world, no agent.
    wait_until(lambda: not any(ssh_lab.others().values()), 15,
               "every namespace to hold only its sshd")
    assert not list((tmp_path / "hosts").rglob("*.pid")) if (tmp_path / "hosts").exists() \
        else True

    down = deploy(ssh_lab, "down", str(hosts), timeout=60)
    assert down.returncode == 1
    assert "could not stop services on host(s) e2" in down.stderr, down.stderr
    assert "host e2:" in down.stdout and "Permission denied" in down.stdout
