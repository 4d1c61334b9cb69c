//! Creating the ros2-client [`Context`]: the DDS domain and where discovery may go.
//!
//! # Discovery stays on this host by default
//!
//! ros2-client's own `ContextOptions` only sets the domain id, so we build the RustDDS
//! `DomainParticipant` ourselves and hand it to [`Context::from_domain_participant`].
//! In [`DiscoveryRange::Loopback`] (the default) the participant is built with
//! `DomainParticipantBuilder::with_only_networks([127.0.0.1])`. What that does in
//! RustDDS 0.15.1 (read from `network/util.rs`, `network/udp_sender.rs`,
//! `network/udp_listener.rs`, `rtps/dp_event_loop.rs`):
//!
//! - multicast sender sockets are created only for interfaces whose address is in the
//!   list *and* that carry the `MULTICAST` flag (`get_local_multicast_ip_addrs_filtered`).
//!   Only `lo` has 127.0.0.1, so SPDP multicast (239.255.0.1) is sent, if at all, with
//!   `IP_MULTICAST_IF = 127.0.0.1`, i.e. it never leaves the host. Linux's `lo` has no
//!   `MULTICAST` flag by default, and then no multicast is sent at all;
//! - multicast groups are joined only on those interfaces;
//! - the unicast locators advertised in SPDP/SEDP are only 127.0.0.1, so peers (also
//!   remote ones, if any could hear us) only ever address us on loopback;
//! - discovery between participants on this host then runs over the "localhost SPDP
//!   peers": every participant also unicasts SPDP to `127.0.0.1:7410 + 250 d + 2 p` for
//!   participant ids `p` in `0..12` (`SPDP_LOCALHOST_PEER_COUNT`).
//!
//! The unicast sockets still bind `0.0.0.0` (RustDDS has no bind-address option), so a
//! datagram from another host would still be *received*; nothing is *sent* off the host
//! unless a remote peer first announced itself to us, which no remote can do without our
//! locators. That caveat is why tests also run inside a private network namespace.
//!
//! **Limit:** with `lo` lacking the `MULTICAST` flag, two participants with ids >= 12
//! only learn of each other through multicast, which is then absent: with more than 12
//! processes per domain, enable multicast on loopback (`ip link set lo multicast on`,
//! still host-local) or use `--discovery subnet`. [`make_context`] warns about it.
//!
//! # Subnet discovery: bound to this host's interfaces
//!
//! [`DiscoveryRange::Subnet`] (like any ROS 2 node with
//! `ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`) builds the participant with
//! `with_only_networks` set to the IPv4 addresses of this network namespace's
//! interfaces that are up and not loopback (see [`subnet_addresses`]), and with
//! RustDDS's same-host loopback preference off: SPDP multicast (239.255.0.1) goes out of
//! those interfaces only, the advertised unicast locators are those addresses, and
//! nothing is sent to 127.0.0.1 (no "localhost SPDP peers", no loopback route to a
//! participant on the same host: it is reached at its interface address). With no such
//! interface the node refuses to start.
//!
//! # Static peers (networks without multicast)
//!
//! [`RosContextConfig::peers`] (`--peers HOST,...` or `ROS_STATIC_PEERS`, ROS 2's name,
//! `;`- or `,`-separated) lists hosts that also get this participant's SPDP
//! announcements by unicast, on every participant slot (ids 0..11) of each: the seventh
//! change of the vendored RustDDS (`DomainParticipantBuilder::initial_peers`,
//! vendor/README.md). With [`DiscoveryRange::Subnet`] the participants still join and
//! advertise the multicast group, and their writers prefer it; with
//! [`DiscoveryRange::Off`] (`--discovery off`, `ROS_AUTOMATIC_DISCOVERY_RANGE=OFF`) they
//! use no multicast at all (the eighth change, `DomainParticipantBuilder::multicast`),
//! so every participant reaches every other by unicast: what a network that drops
//! multicast needs. Off without peers is refused (nothing could be discovered). Peers
//! need subnet or off discovery (a loopback-only participant advertises 127.0.0.1,
//! which another host cannot reach); the configuration is refused otherwise.
//!
//! # Fan-out over loopback multicast
//!
//! The simulator publishes every agent's odometry to every agent: N writers x N
//! readers. By default RustDDS sends a same-host reader its own
//! unicast copy (`same_host_loopback`), i.e. N² datagrams per step from one thread.
//! A participant made with [`RosContextConfig::multicast_fan_out`] turns that
//! preference off when `lo` carries the `MULTICAST` flag: its writers then send one
//! datagram per sample to the readers' advertised multicast locator (239.255.0.1) out
//! of `lo`, which the kernel delivers to every participant of the domain on this host
//! and to nothing beyond it. Readers that advertise no multicast locator, only a
//! loopback one (Fast DDS under `ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`, as rclpy
//! runs; Cyclone DDS with `AllowMulticast false`), get a unicast copy on loopback (the
//! third change of the vendored RustDDS, vendor/README.md: without it they got nothing
//! at all). Without the flag, or with
//! `--discovery subnet`, nothing changes.

use anyhow::{Context as _, bail};
use ros2_client::Context;
use ros2_client::dds::rustdds::DomainParticipantBuilder;
use std::net::{IpAddr, Ipv4Addr};

/// Where DDS discovery may reach.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum DiscoveryRange {
    /// Only this host: RustDDS advertises and multicasts on 127.0.0.1 only (default).
    Loopback,
    /// The local network: bound to this host's non-loopback interfaces, SPDP multicast
    /// on them (see the module docs).
    Subnet,
    /// Only the static peers (`--peers`, `ROS_STATIC_PEERS`), for networks without
    /// multicast: bound to this host's interfaces as `subnet`, but no multicast at all
    /// (no group joined, no multicast locator advertised; the eighth change of the
    /// vendored RustDDS), so everything goes by unicast (ROS 2's
    /// `ROS_AUTOMATIC_DISCOVERY_RANGE=OFF`).
    Off,
}

impl std::fmt::Display for DiscoveryRange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            DiscoveryRange::Loopback => "loopback",
            DiscoveryRange::Subnet => "subnet",
            DiscoveryRange::Off => "off",
        })
    }
}

/// The largest `ROS_DOMAIN_ID` whose RTPS ports fit in 16 bits (7400 + 250 d + ...).
pub const MAX_DOMAIN_ID: u16 = 232;

/// How to create the DDS side of a node.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RosContextConfig {
    /// The DDS domain (`ROS_DOMAIN_ID`).
    pub domain_id: u16,
    /// Where discovery may reach.
    pub discovery: DiscoveryRange,
    /// DDS Security: the node's enclave directory (SROS2 layout, see
    /// `launch_scripts/make_keystore.sh`); `None` = no security (the default).
    pub enclave: Option<std::path::PathBuf>,
    /// Send samples that go to many same-host readers once, by loopback multicast,
    /// when `lo` supports it (see the module docs); for the publisher of fan-out
    /// topics (the realtime simulator). Off by [`Self::from_env`].
    pub multicast_fan_out: bool,
    /// Static peers: hosts that also get SPDP by unicast (`--peers`,
    /// `ROS_STATIC_PEERS`); empty = multicast discovery only (the default).
    pub peers: Vec<Ipv4Addr>,
}

/// Parses a static-peer list (`ROS_STATIC_PEERS` or `--peers`): hosts (IPv4
/// addresses or names, resolved to their IPv4 addresses) separated by `;` (ROS 2) or
/// `,`, blanks ignored. `what` names the source in errors.
pub fn parse_peers(text: &str, what: &str) -> anyhow::Result<Vec<Ipv4Addr>> {
    use std::net::ToSocketAddrs;
    let mut peers = Vec::new();
    for host in text
        .split([';', ','])
        .map(str::trim)
        .filter(|h| !h.is_empty())
    {
        let found: Vec<Ipv4Addr> = match host.parse::<IpAddr>() {
            Ok(IpAddr::V4(a)) => vec![a],
            Ok(IpAddr::V6(_)) => {
                bail!("{what}: peer {host:?} is IPv6; RustDDS's transport is IPv4 only")
            }
            Err(_)
                if !host
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '.') =>
            {
                bail!("{what}: peer {host:?} is neither an IPv4 address nor a host name")
            }
            Err(_) => (host, 0)
                .to_socket_addrs()
                .with_context(|| format!("{what}: cannot resolve peer {host:?}"))?
                .filter_map(|sa| match sa.ip() {
                    IpAddr::V4(a) => Some(a),
                    IpAddr::V6(_) => None,
                })
                .collect(),
        };
        if found.is_empty() {
            bail!("{what}: peer {host:?} has no IPv4 address");
        }
        for a in found {
            if !peers.contains(&a) {
                peers.push(a);
            }
        }
    }
    Ok(peers)
}

/// The addresses a subnet participant is bound to: the IPv4 addresses of this network
/// namespace's interfaces that are up and not loopback (netlink, as RustDDS reads them).
pub fn subnet_addresses() -> Vec<Ipv4Addr> {
    netdev::get_interfaces()
        .into_iter()
        .filter(|i| i.is_up() && !i.is_loopback())
        .flat_map(|i| i.ipv4.into_iter().map(|net| net.addr()))
        .filter(|a| !a.is_loopback())
        .collect()
}

/// The files of an SROS2 enclave, as RustDDS's builtin security plugins read them.
pub const ENCLAVE_FILES: [&str; 6] = [
    "identity_ca.cert.pem",
    "cert.pem",
    "key.pem",
    "permissions_ca.cert.pem",
    "governance.p7s",
    "permissions.p7s",
];

/// The enclave of node `node` in the keystore `keystore` (`KEYSTORE/enclaves/NODE`),
/// checked for every file DDS Security needs.
pub fn enclave_dir(keystore: &std::path::Path, node: &str) -> anyhow::Result<std::path::PathBuf> {
    let dir = keystore.join("enclaves").join(node);
    for f in ENCLAVE_FILES {
        let p = dir.join(f);
        if !p.is_file() {
            bail!(
                "keystore {}: no {} for node {node:?} (make one with \
                 launch_scripts/make_keystore.sh)",
                keystore.display(),
                p.display()
            );
        }
    }
    Ok(dir)
}

#[cfg(feature = "security")]
fn secure(
    builder: DomainParticipantBuilder,
    enclave: &std::path::Path,
) -> anyhow::Result<DomainParticipantBuilder> {
    use ros2_client::dds::rustdds::DomainParticipantSecurityConfigFiles;
    // make_keystore.sh writes unencrypted keys (RustDDS cannot read encrypted ones).
    Ok(builder.builtin_security(
        DomainParticipantSecurityConfigFiles::with_ros_default_names(enclave, String::new()),
    ))
}

#[cfg(not(feature = "security"))]
fn secure(
    _builder: DomainParticipantBuilder,
    enclave: &std::path::Path,
) -> anyhow::Result<DomainParticipantBuilder> {
    bail!(
        "DDS Security requested (enclave {}), but this riskshare was built without it: \
         rebuild with `cargo build --release --features security`",
        enclave.display()
    )
}

impl RosContextConfig {
    /// Reads `ROS_DOMAIN_ID` (default 0) and the discovery range from the command line
    /// (`cli`, wins) or `ROS_AUTOMATIC_DISCOVERY_RANGE` / `ROS_LOCALHOST_ONLY`, and the
    /// static peers from `ROS_STATIC_PEERS`.
    pub fn from_env(cli: Option<DiscoveryRange>) -> anyhow::Result<Self> {
        Self::from_env_with_peers(cli, None)
    }

    /// [`Self::from_env`] with a `--peers` list (`cli_peers`), which replaces
    /// `ROS_STATIC_PEERS` when given.
    pub fn from_env_with_peers(
        cli: Option<DiscoveryRange>,
        cli_peers: Option<&str>,
    ) -> anyhow::Result<Self> {
        let var = |name: &str| std::env::var(name).ok();
        let mut cfg = Self::from_vars(
            cli,
            var("ROS_DOMAIN_ID").as_deref(),
            var("ROS_AUTOMATIC_DISCOVERY_RANGE").as_deref(),
            var("ROS_LOCALHOST_ONLY").as_deref(),
        )?;
        cfg.set_peers(match cli_peers {
            Some(text) => Some((text.to_owned(), "--peers")),
            None => var("ROS_STATIC_PEERS").map(|t| (t, "ROS_STATIC_PEERS")),
        })?;
        Ok(cfg)
    }

    /// Sets the static peers from `source` (the list and where it came from, for
    /// errors); refused with loopback discovery (see the module docs).
    pub fn set_peers(&mut self, source: Option<(String, &str)>) -> anyhow::Result<()> {
        let Some((text, what)) = source else {
            return Ok(());
        };
        let peers = parse_peers(&text, what)?;
        if !peers.is_empty() && self.discovery == DiscoveryRange::Loopback {
            bail!(
                "{what}={text:?} names other hosts, but discovery is loopback-only (which \
                 advertises only 127.0.0.1): add --discovery subnet or \
                 ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET"
            );
        }
        self.peers = peers;
        Ok(())
    }

    /// [`Self::from_env`] with the variables passed in (testable without the process
    /// environment).
    pub fn from_vars(
        cli: Option<DiscoveryRange>,
        domain_id: Option<&str>,
        automatic_range: Option<&str>,
        localhost_only: Option<&str>,
    ) -> anyhow::Result<Self> {
        let domain_id = match domain_id.map(str::trim) {
            None | Some("") => 0,
            Some(text) => {
                let id: u16 = text.parse().with_context(|| {
                    format!("ROS_DOMAIN_ID={text:?} is not an integer in 0..={MAX_DOMAIN_ID}")
                })?;
                if id > MAX_DOMAIN_ID {
                    bail!("ROS_DOMAIN_ID={id} is out of range 0..={MAX_DOMAIN_ID}");
                }
                id
            }
        };
        let discovery = match cli {
            Some(range) => range,
            None => match automatic_range.map(|s| s.trim().to_ascii_uppercase()) {
                Some(ref s) if s == "SUBNET" || s == "SYSTEM_DEFAULT" => DiscoveryRange::Subnet,
                Some(ref s) if s == "LOCALHOST" || s.is_empty() => DiscoveryRange::Loopback,
                Some(ref s) if s == "OFF" => DiscoveryRange::Off,
                Some(other) => bail!(
                    "ROS_AUTOMATIC_DISCOVERY_RANGE={other:?} is not one of SUBNET, LOCALHOST, \
                     OFF, SYSTEM_DEFAULT"
                ),
                None => match localhost_only.map(str::trim) {
                    Some("0") => DiscoveryRange::Subnet,
                    _ => DiscoveryRange::Loopback,
                },
            },
        };
        Ok(Self {
            domain_id,
            discovery,
            enclave: None,
            multicast_fan_out: false,
            peers: Vec::new(),
        })
    }
}

/// Whether the loopback interface of this process's network namespace carries the
/// `MULTICAST` flag; `None` when it cannot be found. Read through netlink (netdev, as
/// RustDDS does), not sysfs: inside `unshare -n` without a fresh `/sys` mount, sysfs
/// still shows the host's interfaces.
pub fn loopback_has_multicast() -> Option<bool> {
    netdev::get_interfaces()
        .into_iter()
        .find(|i| i.is_loopback())
        .map(|i| i.is_multicast())
}

/// Creates the ros2-client context for `cfg`. `expected_participants` (the number of
/// processes that will share the domain) only serves the warning about the
/// localhost-peer limit (see the module docs).
pub fn make_context(
    cfg: &RosContextConfig,
    expected_participants: usize,
) -> anyhow::Result<Context> {
    let builder = DomainParticipantBuilder::new(cfg.domain_id);
    let builder = match cfg.discovery {
        DiscoveryRange::Loopback => {
            let lo_multicast = loopback_has_multicast();
            if expected_participants > 12 && lo_multicast == Some(false) {
                tracing::warn!(
                    "{expected_participants} DDS participants expected on loopback, but `lo` has \
                     no MULTICAST flag: RustDDS probes only 12 localhost participant slots, so \
                     some processes may not discover each other. Run \
                     `ip link set lo multicast on` (host-local) or use --discovery subnet."
                );
            }
            let builder = builder.with_only_networks([IpAddr::V4(Ipv4Addr::LOCALHOST)]);
            if cfg.multicast_fan_out && lo_multicast == Some(true) {
                tracing::info!("fan-out topics sent once by loopback multicast");
                builder.same_host_loopback(false)
            } else {
                builder
            }
        }
        DiscoveryRange::Subnet | DiscoveryRange::Off => {
            let range = cfg.discovery;
            let addrs = subnet_addresses();
            if addrs.is_empty() {
                bail!(
                    "--discovery {range}: this host (network namespace) has no interface that \
                     is up with an IPv4 address other than loopback"
                );
            }
            if range == DiscoveryRange::Off && cfg.peers.is_empty() {
                bail!(
                    "--discovery off (ROS_AUTOMATIC_DISCOVERY_RANGE=OFF) discovers only static \
                     peers, and none were given: add --peers HOST,... or ROS_STATIC_PEERS"
                );
            }
            tracing::info!(?addrs, peers = ?cfg.peers, %range, "discovery bound to");
            builder
                .with_only_networks(addrs)
                .same_host_loopback(false)
                .initial_peers(cfg.peers.iter().copied())
                .multicast(range == DiscoveryRange::Subnet)
        }
    };
    let builder = match &cfg.enclave {
        Some(dir) => secure(builder, dir)?,
        None => builder,
    };
    let participant = builder.build().with_context(|| {
        format!(
            "cannot create the DDS participant (domain {}, discovery {})",
            cfg.domain_id, cfg.discovery
        )
    })?;
    tracing::info!(
        domain = cfg.domain_id,
        discovery = %cfg.discovery,
        secure = cfg.enclave.is_some(),
        participant_id = participant.participant_id(),
        "DDS participant created"
    );
    // Before the context creates its first endpoint (`ros_discovery_info`).
    super::type_hash::announce(&participant);
    Context::from_domain_participant(participant).context("cannot create the ROS 2 context")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_domain_zero_and_loopback() {
        let cfg = RosContextConfig::from_vars(None, None, None, None).unwrap();
        assert_eq!(cfg.domain_id, 0);
        assert_eq!(cfg.discovery, DiscoveryRange::Loopback);
    }

    #[test]
    fn ros_domain_id_is_honoured_and_checked() {
        let cfg = RosContextConfig::from_vars(None, Some("42"), None, None).unwrap();
        assert_eq!(cfg.domain_id, 42);
        let err = RosContextConfig::from_vars(None, Some("233"), None, None).unwrap_err();
        assert!(err.to_string().contains("233"), "{err}");
        let err = RosContextConfig::from_vars(None, Some("x"), None, None).unwrap_err();
        assert!(err.to_string().contains("ROS_DOMAIN_ID"), "{err}");
    }

    #[test]
    fn subnet_needs_an_explicit_opt_in() {
        let by_env = RosContextConfig::from_vars(None, None, Some("SUBNET"), None).unwrap();
        assert_eq!(by_env.discovery, DiscoveryRange::Subnet);
        let localhost = RosContextConfig::from_vars(None, None, Some("LOCALHOST"), None).unwrap();
        assert_eq!(localhost.discovery, DiscoveryRange::Loopback);
        let cli_wins =
            RosContextConfig::from_vars(Some(DiscoveryRange::Loopback), None, Some("SUBNET"), None)
                .unwrap();
        assert_eq!(cli_wins.discovery, DiscoveryRange::Loopback);
        let legacy = RosContextConfig::from_vars(None, None, None, Some("0")).unwrap();
        assert_eq!(legacy.discovery, DiscoveryRange::Subnet);
    }

    #[test]
    fn static_peers_accept_ros_2_and_comma_lists_and_need_subnet() {
        let p = parse_peers(" 10.77.0.2;10.77.0.3 , ;10.77.0.2", "ROS_STATIC_PEERS").unwrap();
        assert_eq!(
            p,
            vec![Ipv4Addr::new(10, 77, 0, 2), Ipv4Addr::new(10, 77, 0, 3)]
        );
        assert_eq!(
            parse_peers("localhost", "--peers").unwrap(),
            vec![Ipv4Addr::LOCALHOST]
        );
        let err = parse_peers("10.77.0.2,::1", "--peers").unwrap_err();
        assert!(err.to_string().contains("\"::1\" is IPv6"), "{err}");
        let err = parse_peers("10.77.0.2,host:7410", "--peers").unwrap_err();
        assert!(
            err.to_string().contains("\"host:7410\" is neither"),
            "{err}"
        );

        let mut subnet =
            RosContextConfig::from_vars(Some(DiscoveryRange::Subnet), None, None, None).unwrap();
        subnet
            .set_peers(Some(("10.77.0.9".into(), "--peers")))
            .unwrap();
        assert_eq!(subnet.peers, vec![Ipv4Addr::new(10, 77, 0, 9)]);
        let mut lo = RosContextConfig::from_vars(None, None, None, None).unwrap();
        let err = lo
            .set_peers(Some(("10.77.0.9".into(), "ROS_STATIC_PEERS")))
            .unwrap_err();
        assert!(err.to_string().contains("ROS_STATIC_PEERS"), "{err}");
        assert!(err.to_string().contains("--discovery subnet"), "{err}");
        lo.set_peers(Some((" ; ".into(), "ROS_STATIC_PEERS")))
            .unwrap();
        assert!(lo.peers.is_empty());
    }

    #[test]
    fn unknown_discovery_range_is_refused_and_off_means_static_peers_only() {
        let off = RosContextConfig::from_vars(None, None, Some("OFF"), None).unwrap();
        assert_eq!(off.discovery, DiscoveryRange::Off);
        let err = RosContextConfig::from_vars(None, None, Some("lan"), None).unwrap_err();
        assert!(err.to_string().contains("LAN"), "{err}");
    }
}
