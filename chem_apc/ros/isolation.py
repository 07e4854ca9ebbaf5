"""Keep a chem_apc ROS graph to itself: its own domain, and DDS on the loopback only.

Two things can make runs on one host see each other, or the network see them:

* the **domain**: :class:`DomainLease` locks the domain a run uses, the caller's
  ``ROS_DOMAIN_ID`` or one it picks that no other chem_apc run on this host holds (an
  ``flock`` on ``<lock dir>/domain-<id>.lock``, released when the run ends or its
  process dies), within 0..101, the range whose ports are safe on Linux; a domain another
  run holds is refused, unless both share it knowingly (``share=True``);
* the **sockets**: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` limits discovery peers
  but Fast DDS still binds sockets on every interface (measured: 0.0.0.0 and the host's
  external address). :func:`loopback_env` supplies a Fast DDS XML profile
  (:func:`loopback_profile_text`) whose only network transport is UDPv4 on 127.0.0.1,
  with discovery by unicast to 127.0.0.1 and no multicast. Measured with Fast DDS 2.14.5
  (ROS 2 Jazzy's rmw_fastrtps_cpp 8.4.3): every UDP socket of every node binds 127.0.0.1;
  Fast DDS's shared-memory transport (kept, as in its default) opens no socket.

:func:`default_env`, which the scenario runner and the test harness use, applies the
profile unless the user names a Fast DDS profile file of their own (it wins) or sets
``CHEM_APC_DDS_LOOPBACK=0``. ``python -m chem_apc.ros.isolation`` prints the profile's
path, for users who start nodes by hand.

Why unicast discovery needs ``maxInitialPeersRange``: ``lo`` carries no multicast, so
participants find each other through the initial peer 127.0.0.1, to which Fast DDS sends
its announcements at the discovery ports of participant ids 0..range-1 only. With Fast
DDS's default range (4) participants 4, 5, ... of a domain never met each other
(measured: 8 late-joining participants, 12 of 56 pairs missed in every round); the
profile covers :data:`MAX_PARTICIPANTS` participants per domain on the host.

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

MAX_PARTICIPANTS = 32
"""Participants per domain on this host that discovery covers: each one announces itself
to the discovery ports of participant ids 0..MAX_PARTICIPANTS-1 on 127.0.0.1 (Fast DDS's
``maxInitialPeersRange``; its default, 4, is fewer than a scenario's nodes)."""


def loopback_profile_text(
    max_participants: int = MAX_PARTICIPANTS,
    shm: bool = True,
    fast_announce: bool = True,
    lease_s: int | None = None,
) -> str:
    """A Fast DDS XML profile: DDS on 127.0.0.1 only, unicast discovery over the loopback.

    UDPv4 restricted to 127.0.0.1 (built-in transports off); discovery by unicast to the
    initial peer 127.0.0.1 at the ports of ``max_participants`` participant ids; no
    multicast locator (``lo`` carries no multicast); the participant's discovery and data
    locators on 127.0.0.1. A participant announces itself 10 times 0.2 s apart when it
    starts, then every 1 s (Fast DDS: 5 times 0.1 s apart, then every 3 s): measured, a
    late joiner otherwise met some earlier participants only at their next periodic
    announcement, about 3 s late (benchmarks/bench_discovery.py); ``fast_announce``
    False keeps Fast DDS's timing. With ``shm`` Fast DDS's shared-memory transport
    carries data between participants of this host too, as in Fast DDS's default (no
    socket; segments in /dev/shm). ``lease_s`` (with ``fast_announce``) is the lease this
    participant announces: the others drop it that long after its last announcement if it
    dies without a goodbye (Fast DDS's default, kept when None: 20 s).
    """
    loop = "<locator><udpv4><address>127.0.0.1</address></udpv4></locator>"
    shm_descriptor = (
        "      <transport_descriptor>\n"
        "        <transport_id>chem_apc_shm</transport_id>\n"
        "        <type>SHM</type>\n"
        "      </transport_descriptor>\n"
        if shm
        else ""
    )
    shm_use = "<transport_id>chem_apc_shm</transport_id>" if shm else ""
    announce = (
        "          <discovery_config>\n"
        "            <initialAnnouncements>\n"
        "              <count>10</count>\n"
        "              <period><nanosec>200000000</nanosec></period>\n"
        "            </initialAnnouncements>\n"
        "            <leaseAnnouncement><sec>1</sec></leaseAnnouncement>\n"
        + (f"            <leaseDuration><sec>{lease_s}</sec></leaseDuration>\n" if lease_s else "")
        + "          </discovery_config>\n"
        if fast_announce
        else ""
    )
    return f"""<?xml version="1.0" encoding="UTF-8" ?>
<!-- chem_apc: Fast DDS on the loopback interface only (see chem_apc/ros/isolation.py). -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>chem_apc_loopback_udp</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>{max_participants}</maxInitialPeersRange>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
      </transport_descriptor>
{shm_descriptor}    </transport_descriptors>
    <participant profile_name="chem_apc_loopback" is_default_profile="true">
      <rtps>
        <builtin>
{announce}          <metatrafficUnicastLocatorList>{loop}</metatrafficUnicastLocatorList>
          <initialPeersList>{loop}</initialPeersList>
        </builtin>
        <userTransports>
          <transport_id>chem_apc_loopback_udp</transport_id>{shm_use}
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
"""


LOOPBACK_PROFILE = loopback_profile_text()
"""The profile :func:`loopback_env` supplies (see :func:`loopback_profile_text`)."""


def _state_dir() -> Path:
    """This user's folder for the profile and the domain locks; refused if another user
    could write into it (they could swap the profile Fast DDS reads)."""
    base = Path(os.environ.get("XDG_RUNTIME_DIR") or tempfile.gettempdir())
    path = base / f"chem_apc-{os.getuid()}"
    path.mkdir(mode=0o700, exist_ok=True)
    info = path.lstat()
    if not path.is_dir() or path.is_symlink() or info.st_uid != os.getuid() or info.st_mode & 0o022:
        raise ConfigError(
            f"{path} must be a folder of this user that no one else may write to; "
            "remove it (or set XDG_RUNTIME_DIR) and run again"
        )
    return path


def loopback_profile_path() -> Path:
    """The Fast DDS loopback profile, written once per user (same text every time)."""
    path = _state_dir() / "fastdds_loopback.xml"
    if not path.is_file() or path.read_text() != LOOPBACK_PROFILE:
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(LOOPBACK_PROFILE)
        tmp.replace(path)
    return path


PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
"""Where Fast DDS looks for an XML profile file (2.x reads the first, 3.x the second)."""


def loopback_env(env: dict[str, str] | None = None) -> dict[str, str]:
    """A copy of ``env`` (default: this process's) with DDS confined to the loopback.

    The profile says everything, so the discovery range is ``SYSTEM_DEFAULT``: with
    ``LOCALHOST`` rmw_fastrtps would add a discovery locator on 0.0.0.0 to the profile's,
    with ``SUBNET`` nothing but ``ROS_STATIC_PEERS``.
    """
    out = dict(os.environ if env is None else env)
    path = str(loopback_profile_path())
    for key in PROFILE_VARIABLES:
        out[key] = path
    out["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"
    out.pop("ROS_LOCALHOST_ONLY", None)
    return out


def localhost_env(env: dict[str, str] | None = None) -> dict[str, str]:
    """A copy of ``env`` with discovery range ``LOCALHOST`` and no profile of chem_apc:
    no discovery peer off the host, but Fast DDS binds its sockets on every interface."""
    out = dict(os.environ if env is None else env)
    out.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    out.pop("ROS_LOCALHOST_ONLY", None)
    return out


LOOPBACK_OPT_OUT = "CHEM_APC_DDS_LOOPBACK"
"""Set to 0 to run the scenario runner's and the test harness's nodes without the loopback
profile (discovery range LOCALHOST, sockets on every interface), e.g. when some of a run's
nodes must be reached from another host (then also set ROS_AUTOMATIC_DISCOVERY_RANGE)."""


def _users_profile(env: dict[str, str]) -> str | None:
    """The user's own Fast DDS profile file named in ``env``, if any (not chem_apc's)."""
    ours = str(_state_dir() / "fastdds_loopback.xml")
    for key in PROFILE_VARIABLES:
        value = env.get(key, "").strip()
        if value and value != ours:
            return value
    return None


def default_env(env: dict[str, str] | None = None) -> dict[str, str]:
    """The environment of a localhost run (the scenario runner's and the test harness's).

    * the user's own profile (``FASTRTPS_DEFAULT_PROFILES_FILE`` or
      ``FASTDDS_DEFAULT_PROFILES_FILE`` naming another file) wins: it is kept, with the
      user's ``ROS_AUTOMATIC_DISCOVERY_RANGE`` (``LOCALHOST`` if unset);
    * ``CHEM_APC_DDS_LOOPBACK=0``: :func:`localhost_env`, the user's
      ``ROS_AUTOMATIC_DISCOVERY_RANGE`` kept (e.g. ``SUBNET`` to reach other hosts);
    * otherwise :func:`loopback_env`: every socket on 127.0.0.1.
    """
    out = dict(os.environ if env is None else env)
    if _users_profile(out) is not None:
        return localhost_env(out)
    if out.get(LOOPBACK_OPT_OUT, "").strip() == "0":
        ours = [out.pop(key) for key in PROFILE_VARIABLES if key in out]  # only ours is left
        if ours and out.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "SYSTEM_DEFAULT":
            del out["ROS_AUTOMATIC_DISCOVERY_RANGE"]  # set with our profile, not by the user
        return localhost_env(out)
    return loopback_env(out)


class DomainLease:
    """A ROS domain owned by one run: the requested one, the caller's ``ROS_DOMAIN_ID``,
    or a free one in 1..101; locked in every case.

    The lock is an ``flock`` on ``<state dir>/domain-<id>.lock`` (so a run killed by
    SIGKILL frees its domain at once): exclusive for a run that owns its domain, shared
    with ``share=True`` (several sharing runs may hold it together; a run that wants it
    exclusively is then refused, and a sharing run is refused while another run owns
    it). A domain held by an ancestor of this process (the test harness, or a script
    that leased it for the runs it starts) counts as this process's own: it is used
    without a second lock.

    Use as a context manager; ``domain`` is the ID; ``owned`` is True when this lease
    picked it; ``inherited`` is the pid of the ancestor that holds it, if one does.
    """

    def __init__(
        self,
        requested: int | None = None,
        env: dict[str, str] | None = None,
        share: bool = False,
    ):
        self.requested = requested
        self.share = share
        self._env = os.environ if env is None else env
        self._fh = None
        self.domain: int | None = None
        self.owned = False
        self.inherited: int | None = None

    def __enter__(self) -> DomainLease:
        self.acquire()
        return self

    def __exit__(self, *exc) -> None:
        self.release()

    def acquire(self) -> int:
        """Take the domain (see the class docstring).

        Raises:
            ConfigError: an unsafe or malformed ID, a domain another chem_apc run holds
                (one line naming it, its pid and how to proceed), or no free domain.
        """
        explicit = self.requested
        if explicit is None and self._env.get("ROS_DOMAIN_ID", "").strip():
            explicit = _parse_domain(self._env["ROS_DOMAIN_ID"])
        if explicit is not None:
            if explicit not in SAFE_DOMAINS:
                raise ConfigError(f"ROS domain {explicit} is outside 0..101, the safe range")
            if not self._try_lock(explicit):
                holder = _holder_pid(explicit)
                if holder is None or not _is_ancestor(holder):
                    raise ConfigError(_held_text(explicit, holder, self.share))
                self.inherited = holder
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
        fh = open(_lock_path(domain), "a+")  # noqa: SIM115 - held open
        mode = fcntl.LOCK_SH if self.share else fcntl.LOCK_EX
        try:
            fcntl.flock(fh, mode | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.close()
            return False
        if not self.share:  # the owner's pid, for the refusal of others and for children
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


def _lock_path(domain: int) -> Path:
    return _state_dir() / f"domain-{domain}.lock"


def _holder_pid(domain: int) -> int | None:
    """The pid written by the run that holds ``domain`` exclusively (None: a sharing run
    holds it, or the file says nothing readable)."""
    try:
        return int(_lock_path(domain).read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return None


def _is_ancestor(pid: int) -> bool:
    """Whether ``pid`` is this process's parent, grandparent, ... (Linux /proc)."""
    current = os.getppid()
    for _ in range(64):
        if current == pid:
            return True
        if current <= 1:
            return False
        try:
            stat = Path(f"/proc/{current}/stat").read_text()
        except OSError:
            return False
        current = int(stat.rsplit(")", 1)[1].split()[1])
    return False


def _held_text(domain: int, holder: int | None, share: bool) -> str:
    who = f"chem_apc run (pid {holder})" if holder is not None else "chem_apc run sharing it"
    if share:
        return (
            f"ROS domain {domain} is owned by another {who}: a run never shares a domain "
            "another run owns; wait for it to finish or choose another --domain"
        )
    return (
        f"ROS domain {domain} is held by another {who}: two runs on one domain record each "
        "other; use another --domain / ROS_DOMAIN_ID (or none: the runner picks a free "
        "one), or pass --share-domain to share it knowingly (the run then fails if a "
        "foreign node publishes on its topics)"
    )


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
