"""Keep a chem_apc ROS graph to itself: its own domain, and DDS on the loopback only.

Two things can make runs on one host see each other, or the network see them:

* the **domain**: the caller's ``ROS_DOMAIN_ID`` is respected; otherwise
  :class:`DomainLease` takes a domain that no other chem_apc run on this host holds (an
  exclusive ``flock`` on ``<lock dir>/domain-<id>.lock``, released when the run ends or
  its process dies), within 0..101, the range whose ports are safe on Linux;
* the **sockets**: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` limits discovery peers
  but Fast DDS still binds sockets on every interface (measured: 0.0.0.0 and the host's
  external address). :func:`loopback_env` supplies a Fast DDS XML profile whose only
  transport is UDPv4 on 127.0.0.1 (built-in transports off) and sets the discovery range
  to ``SUBNET``, whose subnet is then the loopback's. Measured with Fast DDS of ROS 2
  Jazzy (rmw_fastrtps_cpp): every unicast socket binds 127.0.0.1; the one exception is
  the discovery multicast socket, bound to the group address 239.255.0.1 (port 7400 +
  250 x domain) and joined on the loopback only. With the profile and the range left at
  ``LOCALHOST``, rmw_fastrtps adds sockets on 0.0.0.0 and the external address again,
  which is why the range is switched. The same file serves users:
  ``python -m chem_apc.ros.isolation`` prints its path.

Not the default: with the profile, discovery was measured to miss late publishers now and
then (an rto_node's targets and diagnostics reached a subscriber of the same run only as
the last latched sample in 1 of 3 runs of the reactor-column hierarchy; with the profile
plus a loopback initial-peers list, in 1 of 4). So :func:`default_env` applies it only
when ``CHEM_APC_DDS_LOOPBACK=1`` is set; otherwise a run uses discovery range
``LOCALHOST`` (no peers off the host, but sockets bound on every interface).

No rclpy here: this only prepares environments for processes that will start ROS.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path

from chem_apc.errors import ConfigError

SAFE_DOMAINS = range(0, 102)
"""ROS domain IDs whose DDS ports are valid on Linux (0 to 101)."""

LOOPBACK_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<!-- chem_apc: Fast DDS on the loopback interface only (see chem_apc/ros/isolation.py). -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>chem_apc_loopback_udp</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="chem_apc_loopback" is_default_profile="true">
      <rtps>
        <userTransports><transport_id>chem_apc_loopback_udp</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
"""


def _state_dir() -> Path:
    base = Path(os.environ.get("XDG_RUNTIME_DIR") or tempfile.gettempdir())
    path = base / f"chem_apc-{os.getuid()}"
    path.mkdir(mode=0o700, exist_ok=True)
    return path


def loopback_profile_path() -> Path:
    """The Fast DDS loopback profile, written once per user (same text every time)."""
    path = _state_dir() / "fastdds_loopback.xml"
    if not path.is_file() or path.read_text() != LOOPBACK_PROFILE:
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(LOOPBACK_PROFILE)
        tmp.replace(path)
    return path


def loopback_env(env: dict[str, str] | None = None) -> dict[str, str]:
    """A copy of ``env`` (default: this process's) with DDS confined to the loopback."""
    out = dict(os.environ if env is None else env)
    out["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(loopback_profile_path())
    out["FASTDDS_DEFAULT_PROFILES_FILE"] = out["FASTRTPS_DEFAULT_PROFILES_FILE"]
    out["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
    out.pop("ROS_LOCALHOST_ONLY", None)
    return out


LOOPBACK_OPT_IN = "CHEM_APC_DDS_LOOPBACK"
"""Set to 1 to run the scenario runner's and the test harness's nodes on the profile."""


def default_env(env: dict[str, str] | None = None) -> dict[str, str]:
    """The environment of a localhost run: :func:`loopback_env` when ``CHEM_APC_DDS_LOOPBACK``
    is 1, else discovery range ``LOCALHOST`` (see the module docstring for why)."""
    out = dict(os.environ if env is None else env)
    if out.get(LOOPBACK_OPT_IN) == "1":
        return loopback_env(out)
    out["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    out.pop("ROS_LOCALHOST_ONLY", None)
    return out


class DomainLease:
    """A ROS domain for one run: the caller's ``ROS_DOMAIN_ID``, or a free locked one.

    Use as a context manager; ``domain`` is the ID; ``owned`` is True when this lease
    picked it (and holds its lock). The lock is an ``flock``, so a run killed by SIGKILL
    frees its domain at once.
    """

    def __init__(self, requested: int | None = None, env: dict[str, str] | None = None):
        self.requested = requested
        self._env = os.environ if env is None else env
        self._fh = None
        self.domain: int | None = None
        self.owned = False

    def __enter__(self) -> DomainLease:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def acquire(self) -> int:
        """Take the domain (see the class docstring); ConfigError if none is free."""
        explicit = self.requested
        if explicit is None and self._env.get("ROS_DOMAIN_ID", "").strip():
            explicit = _parse_domain(self._env["ROS_DOMAIN_ID"])
        if explicit is not None:
            if explicit not in SAFE_DOMAINS:
                raise ConfigError(f"ROS domain {explicit} is outside 0..101, the safe range")
            self.domain = explicit
            return explicit
        start = os.getpid() % len(SAFE_DOMAINS)
        for offset in range(len(SAFE_DOMAINS)):
            candidate = SAFE_DOMAINS[(start + offset) % len(SAFE_DOMAINS)]
            if candidate == 0:
                continue  # the default domain: other ROS software on the host uses it
            if self._try_lock(candidate):
                self.domain, self.owned = candidate, True
                return candidate
        raise ConfigError(
            "no free ROS domain in 1..101 on this host: every one is held by a chem_apc "
            "run; wait for one to finish or set ROS_DOMAIN_ID"
        )

    def _try_lock(self, domain: int) -> bool:
        fh = open(_state_dir() / f"domain-{domain}.lock", "a+")  # noqa: SIM115 - held open
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.close()
            return False
        fh.seek(0)
        fh.truncate()
        fh.write(f"{os.getpid()}\n")
        fh.flush()
        self._fh = fh
        return True

    def release(self) -> None:
        if self._fh is not None:
            fcntl.flock(self._fh, fcntl.LOCK_UN)
            self._fh.close()
            self._fh = None
        self.owned = False


def _parse_domain(text: str) -> int:
    try:
        return int(text)
    except ValueError as exc:
        raise ConfigError(f"ROS_DOMAIN_ID must be an integer, got {text!r}") from exc


def udp_sockets_of(pid: int) -> list[tuple[str, int]]:
    """The local (address, port) of every IPv4 UDP socket process ``pid`` holds (Linux)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[len("socket:[") : -1])
    found = []
    for line in Path(f"/proc/{pid}/net/udp").read_text().splitlines()[1:]:
        fields = line.split()
        if fields[9] in inodes:
            hex_addr, hex_port = fields[1].split(":")
            octets = bytes.fromhex(hex_addr)[::-1]
            found.append((".".join(str(b) for b in octets), int(hex_port, 16)))
    return sorted(found)


if __name__ == "__main__":
    print(loopback_profile_path())
