//! Who a link serves: the [`PeerPolicy`] of `udpin`, `tcpin` and `tcpout`, and `Peers`, the bounded,
//! expiring table that carries it out — one table for both transports.
//!
//! - [`PeerPolicy::Many`] (ground-station links): a TCP connection is served as it connects; a UDP sender
//!   once it has sent a frame whose CRC checked (garbage never makes a peer). At most [`MAX_PEERS`] are
//!   served; further ones are refused. A UDP peer silent for [`PEER_EXPIRY`] is forgotten (reported
//!   `Disconnected`); a TCP one is served until it closes or stops reading.
//! - [`PeerPolicy::Firmware`] (the firmware link): one peer is served, and only a sender that speaks like a
//!   firmware ([`speaks_like_a_firmware`]) becomes it. While the served firmware is alive (a frame from it
//!   within the policy's `alive`), every other connection or sender is held: nothing is sent to it, its
//!   frames are counted in `frames_refused` and dropped, and it is reported once as refused. Once the
//!   firmware has been silent for `alive`, the held peer that spoke like a firmware most recently takes over
//!   (reported `Connected`), or, if none has, the next sender that does; the firmware that was lost is held
//!   in its turn (if it comes back first, it is simply heard again). At most [`MAX_HELD`] peers are held,
//!   further ones are refused. A held peer is forgotten after [`PEER_EXPIRY`] without a frame whose CRC
//!   checked — a TCP connection is closed then — except a TCP connection that has spoken like a firmware,
//!   which is held while it stays open (it may be a firmware whose other connection is dying).
//!
//! Refusals are reported as [`LinkEvent::Refused`] at most [`REFUSALS_PER_S`] per second (a flood of them
//! must not flood the ground stations with reports); every one is counted in `peers_refused`.

use std::fmt;
use std::time::Duration;

use mavlink::dialects::common::{MavMessage, MavType};
use tokio::time::Instant;

use super::LinkEvent;
use crate::frame::Frame;
use crate::stats::LinkStats;

/// Most peers a [`PeerPolicy::Many`] link serves at once.
pub const MAX_PEERS: usize = 16;

/// Most peers a [`PeerPolicy::Firmware`] link holds besides the firmware it serves.
pub const MAX_HELD: usize = 8;

/// Silence after which a UDP ground station, or a held peer, is forgotten.
pub const PEER_EXPIRY: Duration = Duration::from_secs(10);

/// Most [`LinkEvent::Refused`] reports a link makes per second; the rest are only counted.
pub const REFUSALS_PER_S: u32 = 5;

/// Who a link serves (see the [module](self) documentation).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum PeerPolicy {
    /// Every peer, up to [`MAX_PEERS`]: ground-station links.
    #[default]
    Many,
    /// One firmware at a time, replaced only by a sender that speaks like a firmware once the one served has
    /// been silent for `alive`: the firmware link.
    Firmware {
        /// How long after its last frame the served firmware counts as alive.
        alive: Duration,
    },
}

/// Why a link turned a peer away, held it or dropped it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Refusal {
    /// Held: the firmware this link serves is alive.
    FirmwareAlive {
        /// The firmware's address.
        firmware: String,
        /// The policy's `alive`.
        alive: Duration,
    },
    /// The table is full: this many peers are served (or held) already.
    Full {
        /// The bound.
        limit: usize,
    },
    /// A TCP peer that stopped reading: its send queue filled up, or a write stalled.
    Stalled,
}

impl fmt::Display for Refusal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Refusal::FirmwareAlive { firmware, alive } => write!(
                f,
                "held: the firmware at {firmware} is alive (heard within {} s); another takes over only \
                 once it falls silent",
                alive.as_secs_f64()
            ),
            Refusal::Full { limit } => write!(f, "refused: {limit} peers are taken already"),
            Refusal::Stalled => f.write_str("dropped: it stopped reading (its send queue is full)"),
        }
    }
}

/// Whether `frame` is one a firmware sends on its simulator link: a CRC-checked HIL_ACTUATOR_CONTROLS, or a
/// HEARTBEAT that is not a ground station's (PX4 sends one as soon as it connects). An undecoded frame
/// (unknown id, bad payload) never is.
pub fn speaks_like_a_firmware(frame: &Frame) -> bool {
    match &frame.message {
        Some(MavMessage::HIL_ACTUATOR_CONTROLS(_)) => true,
        Some(MavMessage::HEARTBEAT(heartbeat)) => heartbeat.mavtype != MavType::MAV_TYPE_GCS,
        _ => false,
    }
}

/// How the transport's peers come and go.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Transport {
    /// UDP: a peer is a source address, known by what it sends; silence is all that says it left.
    Datagrams,
    /// TCP: a peer is a connection, [`Peers::admit`]ted when it opens and removed when it closes.
    Stream,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    Served,
    Held,
}

struct Entry<K, S> {
    key: K,
    state: S,
    role: Role,
    /// When it was admitted or last sent a frame whose CRC checked.
    heard: Instant,
    /// When it last spoke like a firmware.
    spoke: Option<Instant>,
}

/// The peer table of one link: who is served, who is held, and their per-peer state `S` (a UDP peer's
/// parser, a TCP connection's writer). Operations report what changed as [`LinkEvent`]s in `out` and count
/// refusals in the link's [`LinkStats`].
pub(crate) struct Peers<K, S> {
    policy: PeerPolicy,
    transport: Transport,
    entries: Vec<Entry<K, S>>,
    stats: std::sync::Arc<LinkStats>,
    /// Start of the current second of refusal reports, and how many were made in it.
    reports: (Instant, u32),
    /// The last instant the link had handled everything that had arrived ([`Peers::caught_up`]).
    caught_up: Instant,
}

impl<K: Copy + Eq + fmt::Display, S> Peers<K, S> {
    /// An empty table.
    pub(crate) fn new(
        policy: PeerPolicy,
        transport: Transport,
        stats: std::sync::Arc<LinkStats>,
    ) -> Self {
        Self {
            policy,
            transport,
            entries: Vec::new(),
            stats,
            reports: (Instant::now(), 0),
            caught_up: Instant::now(),
        }
    }

    /// The link has handled everything that arrived up to `now` (its socket or queue was empty). A firmware's
    /// silence is judged against this instant, not against the time a frame is handled: behind a backlog
    /// (a flood, a stalled process) the firmware's own frames may wait in it, and a stranger's frame from the
    /// same backlog must not find it silent.
    pub(crate) fn caught_up(&mut self, now: Instant) {
        self.caught_up = self.caught_up.max(now);
    }

    fn find(&self, key: K) -> Option<usize> {
        self.entries.iter().position(|e| e.key == key)
    }

    fn count(&self, role: Role) -> usize {
        self.entries.iter().filter(|e| e.role == role).count()
    }

    /// The firmware served (policy [`PeerPolicy::Firmware`]).
    fn firmware(&self) -> Option<usize> {
        match self.policy {
            PeerPolicy::Firmware { .. } => self.entries.iter().position(|e| e.role == Role::Served),
            PeerPolicy::Many => None,
        }
    }

    /// Whether a new firmware may take over: none is served, or the one served had been silent for the
    /// policy's `alive` when the link last caught up.
    fn firmware_replaceable(&self) -> bool {
        match (self.policy, self.firmware()) {
            (PeerPolicy::Firmware { alive }, Some(i)) => {
                self.caught_up >= self.entries[i].heard + alive
            }
            _ => true,
        }
    }

    /// The peers to send to, with their state.
    pub(crate) fn served(&mut self) -> impl Iterator<Item = (K, &mut S)> {
        self.entries
            .iter_mut()
            .filter(|e| e.role == Role::Served)
            .map(|e| (e.key, &mut e.state))
    }

    /// Every peer in the table (served and held), with its state.
    pub(crate) fn all(&mut self) -> impl Iterator<Item = (K, &mut S)> {
        self.entries.iter_mut().map(|e| (e.key, &mut e.state))
    }

    /// The state of a peer in the table (served or held).
    pub(crate) fn state_mut(&mut self, key: K) -> Option<&mut S> {
        let i = self.find(key)?;
        Some(&mut self.entries[i].state)
    }

    /// A connection opened (TCP): served at once under [`PeerPolicy::Many`], held until it speaks like a
    /// firmware under [`PeerPolicy::Firmware`]; refused (false, `state` dropped: the connection closes)
    /// when the table is full.
    pub(crate) fn admit(
        &mut self,
        key: K,
        state: S,
        now: Instant,
        out: &mut Vec<LinkEvent>,
    ) -> bool {
        let (role, limit) = match self.policy {
            PeerPolicy::Many => (Role::Served, MAX_PEERS),
            PeerPolicy::Firmware { .. } => (Role::Held, MAX_HELD),
        };
        if self.count(role) >= limit {
            self.refuse(key, Refusal::Full { limit }, now, out);
            return false;
        }
        if role == Role::Held
            && let Some(refusal) = self.firmware_alive(now)
        {
            self.refuse(key, refusal, now, out);
        }
        self.entries.push(Entry {
            key,
            state,
            role,
            heard: now,
            spoke: None,
        });
        if role == Role::Served {
            out.push(connected(key));
        }
        true
    }

    /// A frame from `key` (parsed, its faults counted): whether to deliver it. A sender new to the table
    /// (UDP) is entered, with the state `make_state` gives, when the policy lets it in.
    pub(crate) fn frame(
        &mut self,
        key: K,
        frame: &Frame,
        now: Instant,
        make_state: impl FnOnce() -> S,
        out: &mut Vec<LinkEvent>,
    ) -> bool {
        if let Some(i) = self.find(key) {
            return self.known(i, frame, now, out);
        }
        // A sender not in the table (UDP).
        let firmware_like = speaks_like_a_firmware(frame);
        let role = match self.policy {
            PeerPolicy::Many if frame.message.is_some() => Role::Served,
            PeerPolicy::Firmware { .. } if firmware_like => Role::Held,
            _ => {
                self.stats.add_frame_refused();
                return false;
            }
        };
        let limit = match role {
            Role::Served => MAX_PEERS,
            Role::Held => MAX_HELD,
        };
        if self.count(role) >= limit {
            self.stats.add_frame_refused();
            self.refuse(key, Refusal::Full { limit }, now, out);
            return false;
        }
        self.entries.push(Entry {
            key,
            state: make_state(),
            role,
            heard: now,
            spoke: firmware_like.then_some(now),
        });
        let i = self.entries.len() - 1;
        if role == Role::Served {
            out.push(connected(key));
            return true;
        }
        if self.firmware_replaceable() {
            self.take_over(i, now, out);
            return true;
        }
        self.stats.add_frame_refused();
        if let Some(refusal) = self.firmware_alive(now) {
            self.refuse(key, refusal, now, out);
        }
        false
    }

    /// A frame on an admitted connection (TCP): whether to deliver it. The frames of a connection removed
    /// already are dropped.
    pub(crate) fn frame_on(
        &mut self,
        key: K,
        frame: &Frame,
        now: Instant,
        out: &mut Vec<LinkEvent>,
    ) -> bool {
        match self.find(key) {
            Some(i) => self.known(i, frame, now, out),
            None => {
                self.stats.add_frame_refused();
                false
            }
        }
    }

    /// A frame from entry `i`.
    fn known(&mut self, i: usize, frame: &Frame, now: Instant, out: &mut Vec<LinkEvent>) -> bool {
        let firmware_like = speaks_like_a_firmware(frame);
        let entry = &mut self.entries[i];
        if frame.message.is_some() || entry.role == Role::Served {
            entry.heard = now;
        }
        if firmware_like {
            entry.spoke = Some(now);
        }
        let role = entry.role;
        match role {
            Role::Served => true,
            Role::Held if firmware_like && self.firmware_replaceable() => {
                self.take_over(i, now, out);
                true
            }
            Role::Held => {
                self.stats.add_frame_refused();
                false
            }
        }
    }

    /// The refusal of a second firmware while the one served is alive (`None` when there is none).
    fn firmware_alive(&self, now: Instant) -> Option<Refusal> {
        let PeerPolicy::Firmware { alive } = self.policy else {
            return None;
        };
        let i = self.firmware()?;
        (now < self.entries[i].heard + alive).then(|| Refusal::FirmwareAlive {
            firmware: self.entries[i].key.to_string(),
            alive,
        })
    }

    /// Held entry `i` becomes the served firmware, alive from `now` (it gets the sensors from here); the one
    /// served before (lost) is held, and is a candidate again only once it speaks like a firmware anew (so
    /// two silent peers never take turns).
    fn take_over(&mut self, i: usize, now: Instant, out: &mut Vec<LinkEvent>) {
        if let Some(old) = self.firmware() {
            self.entries[old].role = Role::Held;
            self.entries[old].spoke = None;
        }
        let entry = &mut self.entries[i];
        entry.role = Role::Served;
        entry.heard = now;
        out.push(connected(entry.key));
    }

    /// A connection closed (TCP): forgotten; reported `Disconnected` when it was served. When that was the
    /// firmware, the held peer that spoke like a firmware most recently takes over at once.
    pub(crate) fn remove(&mut self, key: K, now: Instant, out: &mut Vec<LinkEvent>) {
        let Some(i) = self.find(key) else {
            return;
        };
        let entry = self.entries.swap_remove(i);
        if entry.role == Role::Served {
            out.push(LinkEvent::Disconnected {
                peer: entry.key.to_string(),
            });
            if let (PeerPolicy::Firmware { .. }, Some(next)) = (self.policy, self.successor()) {
                self.take_over(next, now, out);
            }
        }
    }

    /// A served TCP peer that stopped reading: refused, forgotten (its connection closes) and reported.
    pub(crate) fn drop_stalled(&mut self, key: K, now: Instant, out: &mut Vec<LinkEvent>) {
        self.refuse(key, Refusal::Stalled, now, out);
        self.remove(key, now, out);
    }

    /// Does what is due at `now`: expiries, and a held firmware taking over from one that was silent when
    /// the link last caught up.
    pub(crate) fn tick(&mut self, now: Instant, out: &mut Vec<LinkEvent>) {
        let mut i = 0;
        while i < self.entries.len() {
            if self.expiry(i).is_some_and(|at| now >= at) {
                let key = self.entries[i].key;
                self.remove(key, now, out);
            } else {
                i += 1;
            }
        }
        if let (Some(due), Some(next)) = (self.takeover_due(), self.successor())
            && self.caught_up >= due
        {
            self.take_over(next, now, out);
        }
    }

    /// The next instant [`Peers::tick`] has something to do.
    pub(crate) fn next_tick(&self) -> Option<Instant> {
        let expiries = (0..self.entries.len()).filter_map(|i| self.expiry(i));
        let takeover = self.successor().and(self.takeover_due());
        expiries.chain(takeover).min()
    }

    /// When entry `i` is forgotten if nothing is heard from it: served UDP ground stations and held peers
    /// after [`PEER_EXPIRY`], except the firmware served and TCP connections that are served or have spoken
    /// like a firmware.
    fn expiry(&self, i: usize) -> Option<Instant> {
        let entry = &self.entries[i];
        let expires = match (self.policy, entry.role, self.transport) {
            (PeerPolicy::Firmware { .. }, Role::Served, _) => false,
            (_, Role::Served, Transport::Datagrams) => true,
            (_, Role::Served, Transport::Stream) => false,
            (_, Role::Held, Transport::Datagrams) => true,
            (_, Role::Held, Transport::Stream) => entry.spoke.is_none(),
        };
        expires.then(|| entry.heard + PEER_EXPIRY)
    }

    /// When the firmware served falls silent for the policy's `alive`.
    fn takeover_due(&self) -> Option<Instant> {
        let PeerPolicy::Firmware { alive } = self.policy else {
            return None;
        };
        self.firmware().map(|i| self.entries[i].heard + alive)
    }

    /// The held peer that spoke like a firmware most recently.
    fn successor(&self) -> Option<usize> {
        (0..self.entries.len())
            .filter(|&i| self.entries[i].role == Role::Held)
            .filter_map(|i| self.entries[i].spoke.map(|at| (at, i)))
            .max()
            .map(|(_, i)| i)
    }

    /// Counts a refusal and reports it, unless this second's reports are used up.
    fn refuse(&mut self, key: K, reason: Refusal, now: Instant, out: &mut Vec<LinkEvent>) {
        self.stats.add_peer_refused();
        let (since, made) = &mut self.reports;
        if now >= *since + Duration::from_secs(1) {
            *since = now;
            *made = 0;
        }
        if *made < REFUSALS_PER_S {
            *made += 1;
            out.push(LinkEvent::Refused {
                peer: key.to_string(),
                reason,
            });
        }
    }
}

fn connected(key: impl fmt::Display) -> LinkEvent {
    LinkEvent::Connected {
        peer: key.to_string(),
    }
}

#[cfg(test)]
mod tests {
    use std::sync::Arc;

    use mavlink::dialects::common::{HEARTBEAT_DATA, HIL_ACTUATOR_CONTROLS_DATA, STATUSTEXT_DATA};

    use super::*;
    use crate::frame::FrameEncoder;

    const ALIVE: Duration = Duration::from_secs(1);

    fn frame(message: MavMessage) -> Frame {
        FrameEncoder::new(1, 1).encode(&message)
    }

    fn heartbeat(mavtype: MavType) -> Frame {
        frame(MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype,
            ..HEARTBEAT_DATA::default()
        }))
    }

    fn actuators() -> Frame {
        frame(MavMessage::HIL_ACTUATOR_CONTROLS(
            HIL_ACTUATOR_CONTROLS_DATA::default(),
        ))
    }

    fn statustext() -> Frame {
        frame(MavMessage::STATUSTEXT(STATUSTEXT_DATA::default()))
    }

    fn table(policy: PeerPolicy, transport: Transport) -> (Peers<u16, ()>, Arc<LinkStats>) {
        let stats = Arc::new(LinkStats::new());
        (Peers::new(policy, transport, stats.clone()), stats)
    }

    fn firmware_policy() -> PeerPolicy {
        PeerPolicy::Firmware { alive: ALIVE }
    }

    fn served(peers: &mut Peers<u16, ()>) -> Vec<u16> {
        let mut keys: Vec<u16> = peers.served().map(|(k, _)| k).collect();
        keys.sort_unstable();
        keys
    }

    fn kinds(events: &[LinkEvent]) -> Vec<String> {
        events
            .iter()
            .map(|e| match e {
                LinkEvent::Connected { peer } => format!("connected {peer}"),
                LinkEvent::Disconnected { peer } => format!("disconnected {peer}"),
                LinkEvent::Refused { peer, reason } => format!("refused {peer}: {reason}"),
                LinkEvent::Frame(_) => "frame".into(),
            })
            .collect()
    }

    #[test]
    fn only_a_sender_that_speaks_like_a_firmware_is_one() {
        assert!(speaks_like_a_firmware(&heartbeat(
            MavType::MAV_TYPE_QUADROTOR
        )));
        assert!(speaks_like_a_firmware(&heartbeat(
            MavType::MAV_TYPE_GENERIC
        )));
        assert!(speaks_like_a_firmware(&actuators()));
        assert!(!speaks_like_a_firmware(&heartbeat(MavType::MAV_TYPE_GCS)));
        assert!(!speaks_like_a_firmware(&statustext()));
        let mut unknown = heartbeat(MavType::MAV_TYPE_QUADROTOR);
        unknown.message = None;
        assert!(!speaks_like_a_firmware(&unknown), "an undecoded frame");
    }

    #[test]
    fn a_firmware_is_taken_over_only_by_a_firmware_and_only_once_it_is_silent() {
        let (mut peers, stats) = table(firmware_policy(), Transport::Datagrams);
        let t0 = Instant::now();
        let mut out = Vec::new();
        // Neither a ground station's heartbeat nor any other frame makes a firmware.
        for frame in [heartbeat(MavType::MAV_TYPE_GCS), statustext()] {
            assert!(!peers.frame(1, &frame, t0, || (), &mut out));
        }
        assert!(out.is_empty() && served(&mut peers).is_empty());
        assert!(peers.frame(
            1,
            &heartbeat(MavType::MAV_TYPE_GENERIC),
            t0,
            || (),
            &mut out
        ));
        assert_eq!(kinds(&out), ["connected 1"]);
        out.clear();
        // A second firmware while the first is alive: held, reported once, its frames dropped.
        let t1 = t0 + ALIVE / 2;
        assert!(!peers.frame(2, &actuators(), t1, || (), &mut out));
        assert!(!peers.frame(2, &actuators(), t1, || (), &mut out));
        assert_eq!(out.len(), 1, "{:?}", kinds(&out));
        assert!(kinds(&out)[0].starts_with("refused 2: held: the firmware at 1 is alive"));
        assert_eq!(served(&mut peers), [1]);
        out.clear();
        // The first goes on; then it falls silent, and the held one takes over at the moment it is lost.
        assert!(peers.frame(1, &actuators(), t1, || (), &mut out));
        assert_eq!(peers.next_tick(), Some(t1 + ALIVE));
        peers.caught_up(t1 + ALIVE / 2);
        peers.tick(t1 + ALIVE / 2, &mut out);
        assert!(out.is_empty());
        // Not while the link is behind: the firmware's frames may be in its backlog.
        peers.tick(t1 + ALIVE, &mut out);
        assert!(out.is_empty());
        peers.caught_up(t1 + ALIVE);
        peers.tick(t1 + ALIVE, &mut out);
        assert_eq!(kinds(&out), ["connected 2"]);
        assert_eq!(served(&mut peers), [2]);
        out.clear();
        // The old one is held now; back while the new one is alive, it is only dropped.
        assert!(!peers.frame(1, &actuators(), t1 + ALIVE, || (), &mut out));
        let counts = stats.snapshot();
        assert_eq!((counts.peers_refused, counts.frames_refused), (1, 5));
    }

    #[test]
    fn a_lost_firmware_with_nobody_waiting_is_heard_again_without_a_takeover() {
        let (mut peers, _) = table(firmware_policy(), Transport::Datagrams);
        let t0 = Instant::now();
        let mut out = Vec::new();
        peers.frame(1, &actuators(), t0, || (), &mut out);
        out.clear();
        peers.tick(t0 + 3 * ALIVE, &mut out);
        assert!(peers.frame(1, &actuators(), t0 + 3 * ALIVE, || (), &mut out));
        assert!(out.is_empty(), "{:?}", kinds(&out));
        // A new sender after the loss is held until the link has caught up past the loss, then takes over.
        assert!(!peers.frame(3, &actuators(), t0 + 5 * ALIVE, || (), &mut out));
        out.clear();
        peers.caught_up(t0 + 5 * ALIVE);
        peers.tick(t0 + 5 * ALIVE, &mut out);
        assert_eq!(kinds(&out), ["connected 3"]);
        assert!(peers.frame(3, &actuators(), t0 + 5 * ALIVE, || (), &mut out));
    }

    #[test]
    fn held_tcp_connections_are_bounded_and_silent_ones_expire() {
        let (mut peers, stats) = table(firmware_policy(), Transport::Stream);
        let t0 = Instant::now();
        let mut out = Vec::new();
        assert!(peers.admit(100, (), t0, &mut out));
        assert!(out.is_empty(), "no firmware yet: nothing to report");
        assert!(peers.frame_on(100, &heartbeat(MavType::MAV_TYPE_GENERIC), t0, &mut out));
        out.clear();
        let admitted = (0..20u16)
            .filter(|k| peers.admit(k + 1, (), t0, &mut out))
            .count();
        assert_eq!(admitted, MAX_HELD);
        assert_eq!(stats.snapshot().peers_refused, 20);
        assert_eq!(out.len(), REFUSALS_PER_S as usize, "reports are throttled");
        out.clear();
        // A connection that spoke like a firmware stays held; the silent ones are closed at expiry.
        peers.frame_on(1, &actuators(), t0, &mut out);
        peers.frame_on(100, &actuators(), t0 + PEER_EXPIRY, &mut out);
        peers.tick(t0 + PEER_EXPIRY, &mut out);
        assert!(peers.state_mut(1).is_some());
        assert!((2..=MAX_HELD as u16).all(|k| peers.state_mut(k).is_none()));
        assert!(
            out.is_empty(),
            "held peers leave silently: {:?}",
            kinds(&out)
        );
        // The firmware's connection closes: the held speaker takes over at once (PX4 sends its HEARTBEAT
        // once, right after connecting, and then waits for sensors).
        peers.remove(100, t0 + PEER_EXPIRY, &mut out);
        assert_eq!(kinds(&out), ["disconnected 100", "connected 1"]);
        assert!(peers.frame_on(1, &actuators(), t0 + PEER_EXPIRY, &mut out));
        peers.remove(1, t0 + PEER_EXPIRY, &mut out);
        assert!(!peers.frame_on(1, &actuators(), t0 + PEER_EXPIRY, &mut out));
    }

    #[test]
    fn ground_station_peers_need_a_checked_frame_are_bounded_and_expire() {
        let (mut peers, stats) = table(PeerPolicy::Many, Transport::Datagrams);
        let t0 = Instant::now();
        let mut out = Vec::new();
        let mut garbage = statustext();
        garbage.message = None;
        assert!(!peers.frame(1, &garbage, t0, || (), &mut out));
        assert!(out.is_empty());
        for key in 0..(MAX_PEERS as u16 + 3) {
            peers.frame(key, &statustext(), t0, || (), &mut out);
        }
        assert_eq!(served(&mut peers).len(), MAX_PEERS);
        assert_eq!(stats.snapshot().peers_refused, 3);
        out.clear();
        // Peer 0 keeps speaking; the others fall silent and are forgotten.
        peers.frame(0, &statustext(), t0 + PEER_EXPIRY / 2, || (), &mut out);
        assert_eq!(peers.next_tick(), Some(t0 + PEER_EXPIRY));
        peers.tick(t0 + PEER_EXPIRY, &mut out);
        assert_eq!(served(&mut peers), [0]);
        assert_eq!(out.len(), MAX_PEERS - 1);
        assert!(kinds(&out).iter().all(|k| k.starts_with("disconnected")));
    }

    #[test]
    fn tcp_ground_stations_are_served_on_connect_up_to_the_bound() {
        let (mut peers, _) = table(PeerPolicy::Many, Transport::Stream);
        let t0 = Instant::now();
        let mut out = Vec::new();
        for key in 0..(MAX_PEERS as u16 + 1) {
            peers.admit(key, (), t0, &mut out);
        }
        assert_eq!(served(&mut peers).len(), MAX_PEERS);
        assert_eq!(peers.next_tick(), None, "TCP ground stations do not expire");
        out.clear();
        peers.drop_stalled(3, t0, &mut out);
        assert_eq!(
            kinds(&out),
            [
                "refused 3: dropped: it stopped reading (its send queue is full)",
                "disconnected 3"
            ]
        );
    }
}
