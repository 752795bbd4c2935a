//! Helpers for the firmware's own tests (its unit tests and `tests/flight.rs`), behind the `testing`
//! feature: the peers' headers, the shipped airframe, and reading what [`Firmware::handle`] sent back.
//! Not part of the flight stack.

use std::path::Path;

use mavlink::MavHeader;
use mavlink::dialects::common::{
    COMMAND_ACK_DATA, HIL_ACTUATOR_CONTROLS_DATA, MavCmd, MavMessage, MavResult,
};
use protocol::ids::{SIM_COMPONENT_ID, SIM_SYSTEM_ID};
use vehicle_model::Airframe;
use vehicle_model::control::Gains;

use crate::{Firmware, FirmwareConfig, Outgoing, Route};

/// A ground station's header (QGroundControl's ids: system 255, component 190).
pub const GCS: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};

/// The simulator's header (system 1, component 51).
pub const SIM: MavHeader = MavHeader {
    system_id: SIM_SYSTEM_ID as u32,
    component_id: SIM_COMPONENT_ID,
    sequence: 0,
};

/// The shipped PX4 Iris-like X quad, `fixtures/airframes/iris-x.toml`.
pub fn iris_x() -> Airframe {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/airframes/iris-x.toml");
    Airframe::load(&path).expect("fixtures/airframes/iris-x.toml loads")
}

/// The firmware for [`iris_x`] with the default gains and settings.
pub fn firmware() -> Firmware {
    Firmware::new(&iris_x(), &Gains::default(), &FirmwareConfig::default())
}

/// The texts of the STATUSTEXTs in `out`, in order.
pub fn statustexts(out: &[Outgoing]) -> Vec<String> {
    out.iter()
        .filter_map(|o| match &o.message {
            MavMessage::STATUSTEXT(data) => {
                let text: Vec<u8> = data.text.iter().copied().take_while(|&b| b != 0).collect();
                Some(String::from_utf8_lossy(&text).into_owned())
            }
            _ => None,
        })
        .collect()
}

/// The COMMAND_ACKs in `out` with their routes.
pub fn acks(out: &[Outgoing]) -> Vec<(Route, COMMAND_ACK_DATA)> {
    out.iter()
        .filter_map(|o| match &o.message {
            MavMessage::COMMAND_ACK(ack) => Some((o.route, ack.clone())),
            _ => None,
        })
        .collect()
}

/// The result of the single COMMAND_ACK in `out`, after checking it answers `command` from [`GCS`]: one
/// ACK, for that command, sent back on the ground-station route and addressed to the sender.
pub fn gcs_ack(out: &[Outgoing], command: MavCmd) -> MavResult {
    let acks = acks(out);
    assert_eq!(acks.len(), 1, "one COMMAND_ACK per command: {out:?}");
    let (route, ack) = &acks[0];
    assert_eq!(
        *route,
        Route::Gcs,
        "the ACK goes back where the command came from"
    );
    assert_eq!(ack.command, command);
    assert_eq!(
        (ack.target_system, ack.target_component),
        (255, 190),
        "the ACK is addressed to the sender"
    );
    ack.result
}

/// The HIL_ACTUATOR_CONTROLS answers in `out` with their routes.
pub fn actuator_answers(out: &[Outgoing]) -> Vec<(Route, HIL_ACTUATOR_CONTROLS_DATA)> {
    out.iter()
        .filter_map(|o| match &o.message {
            MavMessage::HIL_ACTUATOR_CONTROLS(data) => Some((o.route, data.clone())),
            _ => None,
        })
        .collect()
}
