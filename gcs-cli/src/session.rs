//! One ground-station connection: a [`protocol::link::Link`] (and, for PX4 SITL, a second one to the
//! autopilot's own MAVLink), the [`Telemetry`] folded from them, commands with their COMMAND_ACKs, and waiting
//! in **simulated** time.
//!
//! The session speaks as a ground station (system 255, component 190), sends its own HEARTBEAT at 1 Hz on
//! every link and talks to the firmware (component 1) and the simulator (component 51) only over MAVLink.
//! With one link (the reference firmware, or PX4 HITL over the simulator's serial link) both are reached
//! through hil-server's ground-station output. PX4 SITL answers a ground station only on its own UDP links
//! (14540 + instance for an API client), so [`Session::open_with_autopilot`] adds that link: everything for
//! the autopilot goes out on it and the autopilot is heard only on it, the simulator on the other.

use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use anyhow::{Context as _, anyhow, bail};
use mavlink::dialects::common::{
    COMMAND_ACK_DATA, HEARTBEAT_DATA, MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavParamType,
    MavResult, MavState, MavType, PARAM_REQUEST_READ_DATA, PARAM_SET_DATA, PARAM_VALUE_DATA,
};
use protocol::address::Address;
use protocol::frame::FrameEncoder;
use protocol::ids::{AUTOPILOT_COMPONENT_ID, SIM_COMPONENT_ID, SIM_SYSTEM_ID};
use protocol::link::{Link, LinkEvent, LinkOptions, LinkSender};
use protocol::sim_control::SimCommand;
use protocol::stats::{LinkStats, LinkStatsSnapshot};
use tokio::sync::{broadcast, watch};
use tokio::task::JoinHandle;

use crate::telemetry::Telemetry;

/// The ground station's MAVLink system id (QGroundControl's).
pub const GCS_SYSTEM_ID: u8 = 255;
/// The ground station's component id (MAV_COMP_ID_MISSIONPLANNER).
pub const GCS_COMPONENT_ID: u8 = 190;
/// Most link events the session's reader applies under one lock.
const READ_BATCH: usize = 64;
/// How long to wait for a COMMAND_ACK before resending, wall clock.
const ACK_TIMEOUT: Duration = Duration::from_millis(1000);
/// Sends of one command before giving up.
const COMMAND_ATTEMPTS: u32 = 4;
/// How long to wait for a PARAM_VALUE before asking again, wall clock.
const PARAM_TIMEOUT: Duration = Duration::from_millis(1000);
/// Simulated time that does not advance for this long (wall clock) is a stalled simulator.
const STALL_TIMEOUT: Duration = Duration::from_secs(15);

/// Explains why nothing (or not everything) was heard on `address` after `waited`.
pub fn diagnose_silence(address: &Address, telemetry: &Telemetry, waited: Duration) -> String {
    let waited = waited.as_secs_f64();
    match (
        telemetry.firmware.is_some(),
        telemetry.simulator_heartbeat.is_some(),
    ) {
        (true, false) => format!(
            "heartbeats from the autopilot on {address} but none from the simulator (component \
             {SIM_COMPONENT_ID}) within {waited:.0} s: this link does not go through hil-server, so there is \
             no truth and no sim control. Connect to hil-server's --gcs output instead."
        ),
        (false, true) => format!(
            "the simulator (component {SIM_COMPONENT_ID}) is heard on {address}, but no HEARTBEAT from the \
             autopilot (component {AUTOPILOT_COMPONENT_ID}) within {waited:.0} s: the firmware is not \
             started, not connected to hil-server's --firmware link, or still booting."
        ),
        _ => {
            let any = if telemetry.frames_by_source.is_empty() {
                "nothing was received"
            } else {
                "frames arrived, but no HEARTBEAT from component 1 or 51"
            };
            let serial = if matches!(address, Address::Serial { .. }) {
                ", or a ground station (QGroundControl, MAVProxy) already holding the serial port"
            } else {
                ", or another ground station already bound to this port"
            };
            format!(
                "no HEARTBEAT on {address} within {waited:.0} s ({any}). Likely causes: wrong port (hil-server's \
                 --gcs must send to this address), firmware or simulator not started{serial}."
            )
        }
    }
}

struct Shared {
    telemetry: Mutex<Telemetry>,
}

/// A firmware parameter's value, typed as the firmware reports it (PX4 sends integers bytewise in the
/// float field, MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamValue {
    /// An INT32 (or smaller integer) parameter.
    Int(i32),
    /// A REAL32 parameter.
    Real(f32),
}

impl ParamValue {
    /// Parses `text` as a value of the same type as `like`.
    pub fn parse_like(like: ParamValue, text: &str) -> Option<ParamValue> {
        match like {
            ParamValue::Int(_) => text.trim().parse().ok().map(ParamValue::Int),
            ParamValue::Real(_) => text.trim().parse().ok().map(ParamValue::Real),
        }
    }

    fn from_wire(value: f32, kind: MavParamType) -> ParamValue {
        match kind {
            MavParamType::MAV_PARAM_TYPE_REAL32 | MavParamType::MAV_PARAM_TYPE_REAL64 => {
                ParamValue::Real(value)
            }
            _ => ParamValue::Int(value.to_bits() as i32),
        }
    }

    fn to_wire(self) -> (f32, MavParamType) {
        match self {
            ParamValue::Int(v) => (f32::from_bits(v as u32), MavParamType::MAV_PARAM_TYPE_INT32),
            ParamValue::Real(v) => (v, MavParamType::MAV_PARAM_TYPE_REAL32),
        }
    }
}

impl std::fmt::Display for ParamValue {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ParamValue::Int(v) => write!(f, "{v}"),
            ParamValue::Real(v) => write!(f, "{v}"),
        }
    }
}

/// Which sources a session link is listened to for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Hears {
    /// Everything that arrives.
    All,
    /// Only the simulator (component 51): the autopilot has a link of its own.
    Simulator,
    /// Only the autopilot (component 1).
    Autopilot,
}

impl Hears {
    fn accepts(self, component: u8) -> bool {
        match self {
            Hears::All => true,
            Hears::Simulator => component == SIM_COMPONENT_ID,
            Hears::Autopilot => component == AUTOPILOT_COMPONENT_ID,
        }
    }
}

/// A live ground-station connection.
pub struct Session {
    /// The session's link (the simulator's ground-station output).
    link: Arc<Outlet>,
    /// The autopilot's own link, when it has one (PX4 SITL).
    autopilot: Option<Arc<Outlet>>,
    stats: Arc<LinkStats>,
    local_addr: Option<std::net::SocketAddr>,
    shared: Arc<Shared>,
    changes: watch::Receiver<u64>,
    acks: broadcast::Sender<(u8, COMMAND_ACK_DATA)>,
    params: broadcast::Sender<PARAM_VALUE_DATA>,
    tasks: Vec<JoinHandle<()>>,
}

/// Where the ground station sends on one link: the link's sender, with a sequence number of its own (MAVLink
/// numbers a sender's frames per link: one counter shared by two links would look like lost frames on both).
struct Outlet {
    address: Address,
    sender: LinkSender,
    encoder: Mutex<FrameEncoder>,
}

impl Outlet {
    fn new(link: &Link) -> Arc<Outlet> {
        Arc::new(Outlet {
            address: link.address().clone(),
            sender: link.sender(),
            encoder: Mutex::new(FrameEncoder::new(GCS_SYSTEM_ID, GCS_COMPONENT_ID)),
        })
    }

    /// Encodes `message` with this link's next sequence number and queues it.
    fn send(&self, message: &MavMessage) -> anyhow::Result<()> {
        let frame = lock(&self.encoder).encode(message);
        self.sender
            .send(&frame)
            .with_context(|| format!("sending {} on {}", message_name(message), self.address))
    }
}

impl Drop for Session {
    fn drop(&mut self) {
        for task in &self.tasks {
            task.abort();
        }
    }
}

impl Session {
    /// Opens `address` and starts listening; `record` keeps the telemetry history (checks, experiments).
    pub async fn open(address: &Address, record: bool) -> anyhow::Result<Session> {
        let link = open_link(address).await?;
        Ok(Session::from_link(link, record))
    }

    /// Opens the simulator's ground-station output `simulator` and the autopilot's own MAVLink `autopilot`
    /// (PX4 SITL's API link, `udpin:127.0.0.1:14540` for instance 0).
    pub async fn open_with_autopilot(
        simulator: &Address,
        autopilot: &Address,
        record: bool,
    ) -> anyhow::Result<Session> {
        let sim = open_link(simulator).await?;
        let autopilot = open_link(autopilot).await.with_context(|| {
            format!(
                "the autopilot's MAVLink link {autopilot} (is another ground station or MAVSDK \
                 bound to it?)"
            )
        })?;
        Ok(Session::build(sim, Some(autopilot), record, |_| {}))
    }

    /// Wraps an already open link (tests use [`Link::pair`]).
    pub fn from_link(link: Link, record: bool) -> Session {
        Session::from_link_observed(link, record, |_| {})
    }

    /// Wraps the simulator's ground-station link and, for PX4 SITL, the autopilot's own link, both already
    /// open (the sweep's in-process simulator flying PX4).
    pub fn from_links(simulator: Link, autopilot: Option<Link>, record: bool) -> Session {
        Session::build(simulator, autopilot, record, |_| {})
    }

    /// Wraps an already open link as [`Session::from_link`] does, and hands every event of the link to
    /// `observe` first, on the session's reader task: each frame as received (decoded or not) and each peer
    /// change. For callers that keep more than [`Telemetry`] does (the end-to-end tests keep every truth
    /// sample and every STATUSTEXT); the telemetry is updated, and waiters woken, after `observe` returns.
    pub fn from_link_observed(
        link: Link,
        record: bool,
        observe: impl FnMut(&LinkEvent) + Send + 'static,
    ) -> Session {
        Session::build(link, None, record, observe)
    }

    fn build(
        link: Link,
        autopilot: Option<Link>,
        record: bool,
        observe: impl FnMut(&LinkEvent) + Send + 'static,
    ) -> Session {
        let shared = Arc::new(Shared {
            telemetry: Mutex::new(Telemetry::new(record)),
        });
        let (change_tx, changes) = watch::channel(0_u64);
        let (acks, _) = broadcast::channel(64);
        let (params, _) = broadcast::channel(64);
        let outlet = Outlet::new(&link);
        let stats = link.stats();
        let local_addr = link.local_addr();
        let observe = Arc::new(Mutex::new(observe));
        let change_tx = Arc::new(change_tx);
        let mut tasks = Vec::new();
        let autopilot = autopilot.map(|autopilot| {
            let route = Outlet::new(&autopilot);
            let reader = Reader {
                shared: Arc::clone(&shared),
                acks: acks.clone(),
                params: params.clone(),
                changes: Arc::clone(&change_tx),
                hears: Hears::Autopilot,
            };
            tasks.push(tokio::spawn(reader.run(autopilot, Arc::clone(&observe))));
            route
        });
        let hears = if autopilot.is_some() {
            Hears::Simulator
        } else {
            Hears::All
        };
        let reader = Reader {
            shared: Arc::clone(&shared),
            acks: acks.clone(),
            params: params.clone(),
            changes: change_tx,
            hears,
        };
        tasks.push(tokio::spawn(reader.run(link, observe)));
        let heartbeat_outlets: Vec<Arc<Outlet>> = std::iter::once(Arc::clone(&outlet))
            .chain(autopilot.iter().cloned())
            .collect();
        tasks.push(tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_secs(1));
            loop {
                tick.tick().await;
                let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                    custom_mode: 0,
                    mavtype: MavType::MAV_TYPE_GCS,
                    autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
                    base_mode: MavModeFlag::empty(),
                    system_status: MavState::MAV_STATE_ACTIVE,
                    mavlink_version: 3,
                });
                if heartbeat_outlets.iter().any(|o| o.send(&hb).is_err()) {
                    break;
                }
            }
        }));
        Session {
            link: outlet,
            autopilot,
            stats,
            local_addr,
            shared,
            changes,
            acks,
            params,
            tasks,
        }
    }

    /// The bound local address (for `udpin` on port 0: the port to tell the simulator).
    pub fn local_addr(&self) -> Option<std::net::SocketAddr> {
        self.local_addr
    }

    /// A copy of the telemetry (cheap without history).
    pub fn telemetry(&self) -> Telemetry {
        lock(&self.shared.telemetry).clone()
    }

    /// Reads the telemetry in place.
    pub fn with<R>(&self, f: impl FnOnce(&Telemetry) -> R) -> R {
        f(&lock(&self.shared.telemetry))
    }

    /// The link's counters.
    pub fn link_stats(&self) -> LinkStatsSnapshot {
        self.stats.snapshot()
    }

    /// Latest simulated time, s.
    pub fn sim_time(&self) -> Option<f64> {
        self.with(|t| t.sim_time_s)
    }

    /// Sends a message as the ground station: to the autopilot on its own link when the session has one
    /// (anything not addressed to the simulator), else on the session's link.
    pub fn send(&self, message: &MavMessage) -> anyhow::Result<()> {
        match &self.autopilot {
            Some(autopilot) if target_component(message) != Some(SIM_COMPONENT_ID) => {
                autopilot.send(message)
            }
            _ => self.link.send(message),
        }
    }

    /// The link the autopilot is reached on.
    pub fn autopilot_address(&self) -> &Address {
        &self.autopilot.as_ref().unwrap_or(&self.link).address
    }

    /// Waits (wall clock, at most `timeout`) until both the autopilot and the simulator have sent a HEARTBEAT;
    /// the error explains the likely causes.
    pub async fn wait_for_vehicle(&self, timeout: Duration) -> anyhow::Result<()> {
        let started = Instant::now();
        let ready = |t: &Telemetry| t.firmware.is_some() && t.simulator_heartbeat.is_some();
        self.wait_until(ready, timeout).await.map_err(|_| {
            anyhow!(self.with(|t| match &self.autopilot {
                Some(autopilot) if t.firmware.is_none() => format!(
                    "no HEARTBEAT from the autopilot (component {AUTOPILOT_COMPONENT_ID}) on its own link \
                     {} within {:.0} s: is PX4 started (and booted: it waits for the simulator \
                     first), with this instance's ports?",
                    autopilot.address,
                    started.elapsed().as_secs_f64()
                ),
                _ => diagnose_silence(&self.link.address, t, started.elapsed()),
            }))
        })
    }

    /// Waits until `condition` holds on the telemetry, at most `timeout` of wall-clock time.
    pub async fn wait_until(
        &self,
        condition: impl Fn(&Telemetry) -> bool,
        timeout: Duration,
    ) -> Result<(), tokio::time::error::Elapsed> {
        let mut changes = self.changes.clone();
        tokio::time::timeout(timeout, async {
            loop {
                if self.with(&condition) {
                    return;
                }
                if changes.changed().await.is_err() {
                    // The link closed: nothing will change any more; let the timeout report it.
                    std::future::pending::<()>().await;
                }
            }
        })
        .await
    }

    /// Waits until simulated time reaches `time_s`. Fails if simulated time stops advancing.
    pub async fn until_sim(&self, time_s: f64) -> anyhow::Result<()> {
        let reached = |t: &Telemetry| t.sim_time_s.is_some_and(|now| now >= time_s);
        while !self.wait_sim(reached, f64::INFINITY).await? {}
        Ok(())
    }

    /// Waits until `condition` holds, at most `timeout_s` of simulated time; `Ok(false)` if it never did.
    /// Fails if simulated time stops advancing.
    pub async fn wait_sim(
        &self,
        condition: impl Fn(&Telemetry) -> bool,
        timeout_s: f64,
    ) -> anyhow::Result<bool> {
        let deadline = self.current_sim_time().await? + timeout_s;
        loop {
            let (done, now) =
                self.with(|t| (condition(t), t.sim_time_s.unwrap_or(f64::NEG_INFINITY)));
            if done {
                return Ok(true);
            }
            if now >= deadline {
                return Ok(false);
            }
            let changed = |t: &Telemetry| condition(t) || t.sim_time_s.is_some_and(|s| s > now);
            self.wait_until(changed, STALL_TIMEOUT)
                .await
                .map_err(|_| self.stalled(Some(now)))?;
        }
    }

    fn stalled(&self, at_s: Option<f64>) -> anyhow::Error {
        anyhow!(
            "simulated time {} on {} for {} s: the simulator stopped publishing (paused, exited, or the \
             firmware stopped answering in lockstep)",
            at_s.map_or("never arrived".to_string(), |t| format!(
                "stalled at {t:.2} s"
            )),
            self.link.address,
            STALL_TIMEOUT.as_secs()
        )
    }

    /// Waits `seconds` of simulated time; returns the simulated time reached.
    pub async fn sleep_sim(&self, seconds: f64) -> anyhow::Result<f64> {
        let now = self.current_sim_time().await?;
        self.until_sim(now + seconds).await?;
        self.current_sim_time().await
    }

    /// The latest simulated time, waiting for the first one if none was seen yet.
    pub async fn current_sim_time(&self) -> anyhow::Result<f64> {
        if let Some(t) = self.sim_time() {
            return Ok(t);
        }
        self.wait_until(|t| t.sim_time_s.is_some(), STALL_TIMEOUT)
            .await
            .map_err(|_| self.stalled(None))?;
        self.sim_time().context("no simulated time")
    }

    /// Sends a COMMAND_LONG and waits for its COMMAND_ACK from `target_component` (resending a few times);
    /// returns the ACK's result.
    pub async fn command(
        &self,
        target_system: u8,
        target_component: u8,
        command: MavCmd,
        params: [f32; 7],
    ) -> anyhow::Result<MavResult> {
        let message =
            protocol::mapping::command_long(target_system, target_component, command, params);
        self.command_message(message, target_component, command)
            .await
    }

    async fn command_message(
        &self,
        mut message: MavMessage,
        target_component: u8,
        command: MavCmd,
    ) -> anyhow::Result<MavResult> {
        let mut acks = self.acks.subscribe();
        for attempt in 0..COMMAND_ATTEMPTS {
            if let MavMessage::COMMAND_LONG(data) = &mut message {
                data.confirmation = u8::try_from(attempt).unwrap_or(u8::MAX);
            }
            self.send(&message)?;
            let deadline = tokio::time::Instant::now() + ACK_TIMEOUT;
            loop {
                match tokio::time::timeout_at(deadline, acks.recv()).await {
                    Err(_) => break,
                    Ok(Ok((component, ack)))
                        if component == target_component && ack.command == command =>
                    {
                        return Ok(ack.result);
                    }
                    Ok(Ok(_)) | Ok(Err(broadcast::error::RecvError::Lagged(_))) => {}
                    Ok(Err(broadcast::error::RecvError::Closed)) => {
                        bail!("link {} closed", self.link.address)
                    }
                }
            }
        }
        bail!(
            "no COMMAND_ACK for {command:?} from component {target_component} on {} after {COMMAND_ATTEMPTS} tries",
            self.link.address
        )
    }

    /// Reads the autopilot's parameter `name` (PARAM_REQUEST_READ, resent a few times).
    pub async fn read_param(&self, name: &str) -> anyhow::Result<ParamValue> {
        let request = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: self.autopilot_system()?,
            target_component: AUTOPILOT_COMPONENT_ID,
            param_id: param_id(name)?,
        });
        self.param_exchange(&request, name, None).await
    }

    /// Sets the autopilot's parameter `name` (PARAM_SET) and waits for its echo; returns the value echoed.
    pub async fn set_param(&self, name: &str, value: ParamValue) -> anyhow::Result<ParamValue> {
        let (param_value, param_type) = value.to_wire();
        let set = MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value,
            target_system: self.autopilot_system()?,
            target_component: AUTOPILOT_COMPONENT_ID,
            param_id: param_id(name)?,
            param_type,
        });
        let echoed = self.param_exchange(&set, name, Some(value)).await?;
        if echoed != value {
            bail!("the autopilot kept {name} at {echoed} when set to {value}");
        }
        Ok(echoed)
    }

    /// Sends `message` until a PARAM_VALUE for `name` comes back (with `expected`, when given).
    async fn param_exchange(
        &self,
        message: &MavMessage,
        name: &str,
        expected: Option<ParamValue>,
    ) -> anyhow::Result<ParamValue> {
        let mut values = self.params.subscribe();
        for _ in 0..COMMAND_ATTEMPTS {
            self.send(message)?;
            let deadline = tokio::time::Instant::now() + PARAM_TIMEOUT;
            loop {
                match tokio::time::timeout_at(deadline, values.recv()).await {
                    Err(_) => break,
                    Ok(Ok(value)) if value.param_id.to_str().ok() == Some(name) => {
                        let value = ParamValue::from_wire(value.param_value, value.param_type);
                        if expected.is_none_or(|e| e == value) {
                            return Ok(value);
                        }
                    }
                    Ok(Ok(_)) | Ok(Err(broadcast::error::RecvError::Lagged(_))) => {}
                    Ok(Err(broadcast::error::RecvError::Closed)) => {
                        bail!("link {} closed", self.autopilot_address())
                    }
                }
            }
        }
        bail!(
            "no PARAM_VALUE for {name} from the autopilot on {} after {COMMAND_ATTEMPTS} tries (does it \
             have this parameter?)",
            self.autopilot_address()
        )
    }

    fn autopilot_system(&self) -> anyhow::Result<u8> {
        self.with(|t| t.firmware.as_ref().map(|f| f.system_id))
            .context("no HEARTBEAT from the autopilot (component 1) yet")
    }

    /// Sends a sim-control command to the simulator and requires it accepted.
    pub async fn sim(&self, command: SimCommand) -> anyhow::Result<()> {
        let message = command.to_command_long(SIM_SYSTEM_ID, SIM_COMPONENT_ID);
        let id = match &message {
            MavMessage::COMMAND_LONG(data) => data.command,
            _ => unreachable!("sim-control commands are COMMAND_LONG"),
        };
        let result = self.command_message(message, SIM_COMPONENT_ID, id).await?;
        if result != MavResult::MAV_RESULT_ACCEPTED {
            bail!("the simulator answered {command:?} with {result:?}");
        }
        Ok(())
    }
}

/// Reads one link of a session into the shared telemetry.
struct Reader {
    shared: Arc<Shared>,
    acks: broadcast::Sender<(u8, COMMAND_ACK_DATA)>,
    params: broadcast::Sender<PARAM_VALUE_DATA>,
    changes: Arc<watch::Sender<u64>>,
    hears: Hears,
}

impl Reader {
    /// Applies what has queued up under one lock and announces it with one change, until the link closes.
    async fn run<F: FnMut(&LinkEvent) + Send>(self, mut link: Link, observe: Arc<Mutex<F>>) {
        let mut events = Vec::with_capacity(READ_BATCH);
        while link.recv_many(&mut events, READ_BATCH).await > 0 {
            let now = Instant::now();
            let mut telemetry = lock(&self.shared.telemetry);
            for event in events.drain(..) {
                if let LinkEvent::Frame(frame) = &event
                    && !self.hears.accepts(frame.header.component_id)
                {
                    continue;
                }
                (lock(&observe))(&event);
                let LinkEvent::Frame(frame) = event else {
                    continue;
                };
                let Some(message) = &frame.message else {
                    continue;
                };
                telemetry.apply(&frame.header, message, now);
                match message {
                    MavMessage::COMMAND_ACK(ack) => {
                        let _ = self.acks.send((frame.header.component_id, ack.clone()));
                    }
                    MavMessage::PARAM_VALUE(value) => {
                        let _ = self.params.send(value.clone());
                    }
                    _ => {}
                }
            }
            drop(telemetry);
            self.changes.send_modify(|n| *n = n.wrapping_add(1));
        }
    }
}

async fn open_link(address: &Address) -> anyhow::Result<Link> {
    Link::open(address, &LinkOptions::default())
        .await
        .with_context(|| format!("opening the ground-station link {address}"))
}

/// A parameter name as PARAM_* messages carry it (at most 16 characters).
fn param_id(name: &str) -> anyhow::Result<mavlink::types::CharArray<16>> {
    if name.is_empty() || name.len() > 16 || !name.is_ascii() {
        bail!("parameter name `{name}`: must be 1 to 16 ASCII characters");
    }
    Ok(name.into())
}

/// The component a message is addressed to, for the messages a ground station sends with one.
fn target_component(message: &MavMessage) -> Option<u8> {
    match message {
        MavMessage::COMMAND_LONG(m) => Some(m.target_component),
        MavMessage::COMMAND_INT(m) => Some(m.target_component),
        MavMessage::PARAM_SET(m) => Some(m.target_component),
        MavMessage::PARAM_REQUEST_READ(m) => Some(m.target_component),
        MavMessage::PARAM_REQUEST_LIST(m) => Some(m.target_component),
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) => Some(m.target_component),
        MavMessage::SET_ATTITUDE_TARGET(m) => Some(m.target_component),
        _ => None,
    }
}

fn lock<T>(mutex: &Mutex<T>) -> MutexGuard<'_, T> {
    mutex
        .lock()
        .unwrap_or_else(|poisoned| poisoned.into_inner())
}

fn message_name(message: &MavMessage) -> &'static str {
    use mavlink::Message as _;
    message.message_name()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::telemetry::tests::{debug_vect, heartbeat};
    use mavlink::dialects::common::MavResult;
    use protocol::frame::FrameEncoder;

    fn address() -> Address {
        "udpin:127.0.0.1:14550".parse().unwrap()
    }

    #[test]
    fn silence_names_address_and_causes() {
        let t = Telemetry::new(false);
        let m = diagnose_silence(&address(), &t, Duration::from_secs(5));
        assert!(m.contains("udpin:127.0.0.1:14550"), "{m}");
        assert!(m.contains("wrong port") && m.contains("not started"), "{m}");
        let serial: Address = "serial:/dev/ttyACM0:921600".parse().unwrap();
        let m = diagnose_silence(&serial, &t, Duration::from_secs(5));
        assert!(m.contains("holding the serial port"), "{m}");
    }

    #[test]
    fn missing_simulator_is_named() {
        let mut t = Telemetry::new(false);
        t.apply(
            &crate::telemetry::tests::header(1),
            &heartbeat(0, false),
            Instant::now(),
        );
        let m = diagnose_silence(&address(), &t, Duration::from_secs(5));
        assert!(m.contains("none from the simulator"), "{m}");
    }

    #[tokio::test]
    async fn the_observer_sees_each_frame_before_the_telemetry_does() {
        let (gcs_side, sim_side) = Link::pair();
        let seen = Arc::new(Mutex::new(Vec::new()));
        let session = {
            let seen = Arc::clone(&seen);
            Session::from_link_observed(gcs_side, false, move |event| {
                if let LinkEvent::Frame(frame) = event {
                    lock(&seen).push(frame.header.component_id);
                }
            })
        };
        let mut fw = FrameEncoder::new(1, AUTOPILOT_COMPONENT_ID);
        let _ = sim_side.sender().send(&fw.encode(&heartbeat(0, false)));
        session
            .wait_until(|t| t.firmware.is_some(), Duration::from_secs(5))
            .await
            .unwrap();
        assert_eq!(*lock(&seen), [AUTOPILOT_COMPONENT_ID]);
    }

    #[tokio::test]
    async fn commands_wait_for_their_ack_and_time_follows_the_simulator() {
        let (gcs_side, mut sim_side) = Link::pair();
        let session = Session::from_link(gcs_side, true);
        let sim_tx = sim_side.sender();
        let sim = Arc::new(Mutex::new(FrameEncoder::new(1, SIM_COMPONENT_ID)));
        let mut fw = FrameEncoder::new(1, AUTOPILOT_COMPONENT_ID);
        let send = {
            let (sim, sim_tx) = (Arc::clone(&sim), sim_tx.clone());
            move |m: &MavMessage| {
                let _ = sim_tx.send(&lock(&sim).encode(m));
            }
        };
        send(&heartbeat(0, false));
        let _ = sim_tx.send(&fw.encode(&heartbeat(0, false)));
        // The simulator's clock: 20 ms of simulated time per tick.
        let clock = {
            let send = send.clone();
            tokio::spawn(async move {
                let mut t = 0.0;
                loop {
                    t += 0.02;
                    send(&debug_vect("truth_pos", t, [0.0; 3]));
                    tokio::time::sleep(Duration::from_millis(2)).await;
                }
            })
        };
        let responder = tokio::spawn(async move {
            while let Some(event) = sim_side.recv().await {
                let LinkEvent::Frame(frame) = event else {
                    continue;
                };
                if let Some(MavMessage::COMMAND_LONG(c)) = frame.message {
                    send(&MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                        command: c.command,
                        result: MavResult::MAV_RESULT_ACCEPTED,
                        ..COMMAND_ACK_DATA::default()
                    }));
                }
            }
        });
        session
            .wait_for_vehicle(Duration::from_secs(5))
            .await
            .unwrap();
        session.sim(SimCommand::Release).await.unwrap();
        let before = session.current_sim_time().await.unwrap();
        let reached = session.sleep_sim(0.2).await.unwrap();
        assert!(reached >= before + 0.2);
        let history_len = session.with(|t| {
            t.history
                .as_ref()
                .map_or(0, |h| h.truth_pos_ned_m.all().len())
        });
        assert!(history_len >= 10);
        clock.abort();
        responder.abort();
    }
}
