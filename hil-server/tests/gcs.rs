//! A ground station on UDP (it listens, the server sends to it, as QGroundControl on 14550): it sees the
//! routed firmware heartbeat, the simulator's heartbeat and truth, reaches the firmware through the
//! server, and gets a COMMAND_ACK for valid and invalid sim-control commands.

mod common;

use common::{Peer, Running, iris_config, open, start};
use hil_server::Speed;
use mavlink::dialects::common::{MavCmd, MavMessage, MavResult, MavType};
use protocol::link::Link;

/// A server at 4× real time with a ground station on UDP (listening, as QGroundControl does) and an
/// in-process firmware that has sent its heartbeat.
async fn start_with_a_udp_ground_station() -> (Running, Peer, Peer) {
    let mut config = iris_config();
    config.speed = Speed::Factor(4.0);
    let gcs = Peer::gcs(open("udpin:127.0.0.1:0").await);
    let gcs_port = gcs.link.local_addr().expect("bound").port();
    let to_gcs = open(&format!("udpout:127.0.0.1:{gcs_port}")).await;
    let (server_end, firmware_end) = Link::pair();
    let server = start(config, server_end, vec![to_gcs]);
    let mut firmware = Peer::firmware(firmware_end);
    firmware.heartbeat();
    (server, gcs, firmware)
}

#[tokio::test]
async fn ground_station_over_udp() {
    let (server, mut gcs, mut firmware) = start_with_a_udp_ground_station().await;

    // The firmware's heartbeat (component 1), the simulator's (component 51) and truth from 51; no HIL
    // traffic (it stays on the firmware link).
    let (mut firmware_heartbeat, mut sim_heartbeat, mut truth, mut truth_pos) =
        (false, false, false, false);
    while !(firmware_heartbeat && sim_heartbeat && truth && truth_pos) {
        gcs.next(|f| {
            match (&f.message, f.header.component_id) {
                (Some(MavMessage::HEARTBEAT(hb)), 1) => {
                    assert_eq!(hb.mavtype, MavType::MAV_TYPE_QUADROTOR);
                    firmware_heartbeat = true;
                }
                (Some(MavMessage::HEARTBEAT(hb)), 51) => {
                    assert_eq!(hb.mavtype, MavType::MAV_TYPE_GENERIC);
                    assert_eq!(hb.mavlink_version, 3);
                    sim_heartbeat = true;
                }
                (Some(MavMessage::HIL_STATE_QUATERNION(_)), 51) => truth = true,
                (Some(MavMessage::DEBUG_VECT(v)), 51) if v.name.to_str() == Ok("truth_pos") => {
                    truth_pos = true
                }
                (Some(MavMessage::HIL_SENSOR(_) | MavMessage::HIL_ACTUATOR_CONTROLS(_)), _) => {
                    panic!("HIL traffic leaked to a ground station")
                }
                _ => {}
            }
            Some(())
        })
        .await;
    }
    // Traffic for the autopilot reaches the firmware.
    gcs.command(
        1,
        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        [1.0, 0.0, 0.0, 0.0],
    );
    let arm = firmware
        .next(|f| match &f.message {
            Some(MavMessage::COMMAND_LONG(c)) => {
                Some((c.command, f.header.system_id, f.header.component_id))
            }
            _ => None,
        })
        .await;
    assert_eq!(arm, (MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 255, 190));

    // A valid sim command is accepted.
    gcs.command(51, MavCmd::MAV_CMD_WAYPOINT_USER_1, [2.0, 0.0, 0.0, 0.5]);
    let ack = gcs.next_ack().await;
    assert_eq!(ack.command, MavCmd::MAV_CMD_WAYPOINT_USER_1);
    assert_eq!(ack.result, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!((ack.target_system, ack.target_component), (255, 190));

    // An invalid parameter is denied, with a STATUSTEXT naming it.
    gcs.command(51, MavCmd::MAV_CMD_USER_1, [10.0, 0.0, 0.0, -1.0]);
    let ack = gcs.next_ack().await;
    assert_eq!(ack.command, MavCmd::MAV_CMD_USER_1);
    assert_eq!(ack.result, MavResult::MAV_RESULT_DENIED);
    let reason = gcs.statustext_containing("param4").await;
    assert!(reason.contains("HOLD_ATTITUDE"), "{reason}");

    // A command the simulator does not know is unsupported.
    gcs.command(51, MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0; 4]);
    let ack = gcs.next_ack().await;
    assert_eq!(ack.command, MavCmd::MAV_CMD_NAV_TAKEOFF);
    assert_eq!(ack.result, MavResult::MAV_RESULT_UNSUPPORTED);
    gcs.statustext_containing("not a simulator command").await;

    let summary = server.stop().await;
    assert_eq!(summary.faults.refused_commands, 2);
    assert!(summary.links[1].frames_out > 0);
    assert!(summary.links[1].frames_in >= 4);
}

/// The simulated time of the next `n` HIL_STATE_QUATERNION from the simulator.
async fn truth_times(gcs: &mut Peer, n: usize) -> Vec<u64> {
    let mut times = Vec::with_capacity(n);
    while times.len() < n {
        let t = gcs
            .next(|f| match (&f.message, f.header.component_id) {
                (Some(MavMessage::HIL_STATE_QUATERNION(s)), 51) => Some(s.time_usec),
                _ => None,
            })
            .await;
        times.push(t);
    }
    times
}

/// Sends SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION, `interval_us`) to the simulator and waits for its ACK.
async fn set_truth_interval(gcs: &mut Peer, interval_us: f32) -> MavResult {
    gcs.command(
        51,
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [115.0, interval_us, 0.0, 0.0],
    );
    let ack = gcs.next_ack().await;
    assert_eq!(ack.command, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL);
    ack.result
}

#[tokio::test]
async fn a_ground_station_sets_the_truth_interval() {
    let (server, mut gcs, _firmware) = start_with_a_udp_ground_station().await;

    // Intervals after the first truth seen (which may follow the start or the change at any step).
    let every = |times: &[u64]| {
        times[1..]
            .windows(2)
            .map(|w| w[1] - w[0])
            .collect::<Vec<_>>()
    };
    assert_eq!(
        every(&truth_times(&mut gcs, 5).await),
        [20_000; 3],
        "the default"
    );

    assert_eq!(
        set_truth_interval(&mut gcs, 100_000.0).await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(every(&truth_times(&mut gcs, 5).await), [100_000; 3]);

    // Off: two wall seconds (eight simulated) of the simulator's SYSTEM_TIME and no truth in between.
    assert_eq!(
        set_truth_interval(&mut gcs, -1.0).await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    for _ in 0..3 {
        gcs.next(|f| match (&f.message, f.header.component_id) {
            (Some(MavMessage::HIL_STATE_QUATERNION(_)), 51) => panic!("truth sent while off"),
            (Some(MavMessage::SYSTEM_TIME(_)), 51) => Some(()),
            _ => None,
        })
        .await;
    }

    // A bad interval is refused and changes nothing; 0 asks for the default again.
    assert_eq!(
        set_truth_interval(&mut gcs, -5.0).await,
        MavResult::MAV_RESULT_DENIED
    );
    assert_eq!(
        set_truth_interval(&mut gcs, 0.0).await,
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(every(&truth_times(&mut gcs, 5).await), [20_000; 3]);
    server.stop().await;
}

/// Answers the firmware's next `n` HIL_SENSOR (lockstep), then counts the HIL_ACTUATOR_CONTROLS the ground
/// station received before the third truth message that followed.
async fn actuators_forwarded(gcs: &mut Peer, firmware: &mut Peer, n: usize) -> usize {
    for _ in 0..n {
        let sensor = firmware.next_sensor().await;
        firmware.answer(sensor.time_usec, &[0.5; 4]);
    }
    let (mut forwarded, mut truths) = (0, 0);
    while truths < 3 {
        gcs.next(|f| match (&f.message, f.header.component_id) {
            (Some(MavMessage::HIL_ACTUATOR_CONTROLS(_)), 1) => {
                forwarded += 1;
                Some(())
            }
            (Some(MavMessage::HIL_STATE_QUATERNION(_)), 51) => {
                truths += 1;
                Some(())
            }
            _ => None,
        })
        .await;
    }
    forwarded
}

#[tokio::test]
async fn hil_actuator_controls_reach_ground_stations_only_when_asked() {
    let (server, mut gcs, mut firmware) = start_with_a_udp_ground_station().await;
    assert_eq!(
        actuators_forwarded(&mut gcs, &mut firmware, 20).await,
        0,
        "not forwarded by default"
    );
    gcs.command(
        51,
        MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        [93.0, 1.0, 0.0, 0.0],
    );
    let ack = gcs.next_ack().await;
    assert_eq!(
        (ack.command, ack.result),
        (
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            MavResult::MAV_RESULT_ACCEPTED
        )
    );
    let forwarded = actuators_forwarded(&mut gcs, &mut firmware, 20).await;
    assert!(forwarded > 0, "forwarded once asked");

    // A command id the dialect lacks is answered UNSUPPORTED by number.
    let unknown = protocol::command::command_ack_frame(
        &mut protocol::FrameEncoder::new(255, 190),
        42_000,
        MavResult::MAV_RESULT_UNSUPPORTED,
        1,
        51,
    );
    let mut payload = [0u8; 33];
    payload[28..30].copy_from_slice(&42_000u16.to_le_bytes());
    payload[30..32].copy_from_slice(&[1, 51]);
    let header = mavlink::MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    let command = protocol::Frame::encode_raw(header, protocol::command::COMMAND_LONG_ID, &payload);
    gcs.link.sender().send(&command).expect("sent");
    let answered = gcs
        .next(|f| {
            (f.msg_id == protocol::command::COMMAND_ACK_ID && f.message.is_none())
                .then(|| f.payload()[..3].to_vec())
        })
        .await;
    assert_eq!(answered, unknown.payload()[..3].to_vec());
    server.stop().await;
}
