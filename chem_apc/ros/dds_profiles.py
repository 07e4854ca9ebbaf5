"""Fast DDS profiles for hosts on a plant network without multicast: static peers.

Plant networks rarely pass multicast, and SPDP (DDS discovery) uses multicast by default.
:func:`static_peers_profile_text` makes a Fast DDS XML profile for one host: UDPv4 only
on that host's address and 127.0.0.1 (``interfaceWhiteList``; built-in transports and
shared memory off, so nothing goes round the network), discovery by unicast to a fixed
list of peer hosts (``initialPeersList``, each at the discovery ports of
``max_participants`` participant ids), no multicast locator. Use it on every host of the
APC (the DCS side's gateway, the controller host)::

    python -m chem_apc.ros.dds_profiles --own 10.77.0.2 --peer 10.77.0.1 > apc_host.xml
    export FASTRTPS_DEFAULT_PROFILES_FILE=$PWD/apc_host.xml
    export ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET

No rclpy here: this only writes text for processes that will start ROS. DDS security
(SROS2: ``ROS_SECURITY_ENABLE``, a keystore per host) goes on top of this profile; see
docs/plant_connection.md.
"""

from __future__ import annotations

import argparse
import ipaddress
import sys

from chem_apc.errors import ConfigError
from chem_apc.ros.isolation import MAX_PARTICIPANTS


def _locator(address: str) -> str:
    return f"<locator><udpv4><address>{address}</address></udpv4></locator>"


def static_peers_profile_text(
    own: str, peers: list[str], max_participants: int = MAX_PARTICIPANTS
) -> str:
    """The profile of the host at ``own`` that discovers the hosts at ``peers``."""
    for address in [own, *peers]:
        try:
            ipaddress.IPv4Address(address)
        except ValueError as exc:
            raise ConfigError(f"static peers profile: '{address}' is not an IPv4 address") from exc
    initial = "".join(_locator(a) for a in [own, *peers, "127.0.0.1"])
    return f"""<?xml version="1.0" encoding="UTF-8" ?>
<!-- chem_apc: Fast DDS with static peers, no multicast (chem_apc/ros/dds_profiles.py). -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>chem_apc_static_udp</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>{max_participants}</maxInitialPeersRange>
        <interfaceWhiteList><address>{own}</address><address>127.0.0.1</address></interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="chem_apc_static_peers" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>10</count>
              <period><nanosec>200000000</nanosec></period>
            </initialAnnouncements>
            <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
          </discovery_config>
          <metatrafficUnicastLocatorList>{_locator(own)}</metatrafficUnicastLocatorList>
          <initialPeersList>{initial}</initialPeersList>
        </builtin>
        <userTransports><transport_id>chem_apc_static_udp</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
"""


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m chem_apc.ros.dds_profiles",
        description="print a Fast DDS static-peers profile (no multicast) for one host",
    )
    p.add_argument("--own", required=True, help="this host's IPv4 address on the APC network")
    p.add_argument("--peer", action="append", required=True, help="a peer host (repeatable)")
    args = p.parse_args(argv)
    try:
        sys.stdout.write(static_peers_profile_text(args.own, args.peer))
    except ConfigError as exc:
        print(f"[FATAL] {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
