//! The runner on in-process link pairs (and once on UDP loopback, port 0): routing, speaking first,
//! shutdown and a closed simulator link.

use std::time::Duration;

use mavlink::MavHeader;
use mavlink::dialects::common::{COMMAND_LONG_DATA, MavCmd, MavMessage, MavResult};
use nalgebra::Vector3;
use protocol::frame::{Frame, FrameEncoder};
use protocol::link::{Link, LinkEvent, LinkOptions};
use protocol::mapping;
use tokio::sync::oneshot;
use vehicle_model::airframe::Airframe;
use vehicle_model::control::Gains;
use vehicle_model::sensors::ImuSample;

use super::*;
use crate::firmware::FirmwareConfig;

/// Guards against a hang only; the behaviour under test never waits on it.
const HANG_GUARD: Duration = Duration::from_secs(30);

fn firmware() -> Firmware {
    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures/airframes/iris-x.toml");
    Firmware::new(
        &Airframe::load(&path).unwrap(),
        &Gains::default(),
        &FirmwareConfig::default(),
    )
}

/// The next frame on `link` whose message satisfies `wanted`.
async fn next(link: &mut Link, wanted: impl Fn(&MavMessage) -> bool) -> Frame {
    tokio::time::timeout(HANG_GUARD, async {
        loop {
            match link.recv().await {
                Some(LinkEvent::Frame(frame)) if frame.message.as_ref().is_some_and(&wanted) => {
                    return *frame;
                }
                Some(_) => {}
                None => panic!("link closed"),
            }
        }
    })
    .await
    .expect("the frame never came")
}

fn hil_sensor(time_usec: u64) -> MavMessage {
    let imu = ImuSample {
        time_s: mapping::time_s(time_usec),
        accel_frd_m_s2: Vector3::new(0.0, 0.0, -9.80665),
        gyro_frd_rad_s: Vector3::zeros(),
    };
    mapping::hil_sensor(time_usec, &imu, None, None, 0, false)
}

fn unknown_command() -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_DO_SET_SERVO,
        target_system: 1,
        target_component: 1,
        ..COMMAND_LONG_DATA::DEFAULT
    })
}

fn is_heartbeat(m: &MavMessage) -> bool {
    matches!(m, MavMessage::HEARTBEAT(_))
}

#[tokio::test]
async fn without_a_gcs_link_everything_shares_the_simulator_link() {
    let (firmware_end, mut sim) = Link::pair();
    let (stop, stopped) = oneshot::channel::<()>();
    let runner = tokio::spawn(run(firmware(), firmware_end, None, async {
        stopped.await.ok();
    }));
    let heartbeat = next(&mut sim, is_heartbeat).await;
    assert_eq!(
        (heartbeat.header.system_id, heartbeat.header.component_id),
        (1, 1)
    );

    let mut simulator = FrameEncoder::new(1, 51);
    sim.sender()
        .send(&simulator.encode(&hil_sensor(4_000)))
        .unwrap();
    let answer = next(&mut sim, |m| {
        matches!(m, MavMessage::HIL_ACTUATOR_CONTROLS(_))
    })
    .await;
    let Some(MavMessage::HIL_ACTUATOR_CONTROLS(controls)) = answer.message else {
        unreachable!()
    };
    assert_eq!(controls.time_usec, 4_000);

    // A ground station's command routed through the simulator is answered on the simulator link.
    let gcs_header = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    sim.sender()
        .send(&Frame::encode(gcs_header, &unknown_command()))
        .unwrap();
    let ack = next(&mut sim, |m| matches!(m, MavMessage::COMMAND_ACK(_))).await;
    let Some(MavMessage::COMMAND_ACK(ack)) = ack.message else {
        unreachable!()
    };
    assert_eq!(ack.result, MavResult::MAV_RESULT_UNSUPPORTED);
    assert_eq!((ack.target_system, ack.target_component), (255, 190));

    stop.send(()).unwrap();
    runner.await.unwrap().unwrap();
}

#[tokio::test]
async fn with_a_gcs_link_telemetry_and_hil_traffic_take_their_own_links() {
    let (firmware_sim, mut sim) = Link::pair();
    let (firmware_gcs, mut gcs) = Link::pair();
    let (stop, stopped) = oneshot::channel::<()>();
    let runner = tokio::spawn(run(firmware(), firmware_sim, Some(firmware_gcs), async {
        stopped.await.ok();
    }));
    // Both peers hear the vehicle first.
    next(&mut sim, is_heartbeat).await;
    next(&mut gcs, is_heartbeat).await;

    let mut simulator = FrameEncoder::new(1, 51);
    for i in 1..=20 {
        sim.sender()
            .send(&simulator.encode(&hil_sensor(i * 4_000)))
            .unwrap();
        next(&mut sim, |m| {
            matches!(m, MavMessage::HIL_ACTUATOR_CONTROLS(_))
        })
        .await;
    }
    // Telemetry went to the ground station, not to the simulator.
    next(&mut gcs, |m| matches!(m, MavMessage::ATTITUDE(_))).await;
    let mut ground = FrameEncoder::new(255, 190);
    gcs.sender()
        .send(&ground.encode(&unknown_command()))
        .unwrap();
    next(&mut gcs, |m| matches!(m, MavMessage::COMMAND_ACK(_))).await;

    stop.send(()).unwrap();
    let summary = runner.await.unwrap().unwrap();
    let received: Vec<(&str, u64)> = summary
        .links
        .iter()
        .map(|link| (link.name.as_str(), link.stats.frames_in))
        .collect();
    assert_eq!(received, [("sim", 20), ("gcs", 1)], "{summary:?}");
    while let Some(event) = sim.recv().await {
        if let LinkEvent::Frame(frame) = event {
            let message = frame.message.unwrap();
            assert!(
                matches!(
                    message,
                    MavMessage::HEARTBEAT(_) | MavMessage::HIL_ACTUATOR_CONTROLS(_)
                ),
                "only HIL traffic and heartbeats on the simulator link: {message:?}"
            );
        }
    }
}

#[tokio::test]
async fn a_closed_simulator_link_ends_the_run_with_its_address() {
    let (firmware_end, sim) = Link::pair();
    drop(sim);
    let error = run(firmware(), firmware_end, None, std::future::pending())
        .await
        .unwrap_err();
    assert!(error.to_string().starts_with("simulator link"), "{error}");
}

#[tokio::test]
async fn speaks_first_over_udp() {
    let options = LinkOptions::default();
    let mut sim = Link::open(&"udpin:127.0.0.1:0".parse().unwrap(), &options)
        .await
        .unwrap();
    let port = sim.local_addr().unwrap().port();
    let firmware_end = Link::open(
        &format!("udpout:127.0.0.1:{port}").parse().unwrap(),
        &options,
    )
    .await
    .unwrap();
    let (stop, stopped) = oneshot::channel::<()>();
    let runner = tokio::spawn(run(firmware(), firmware_end, None, async {
        stopped.await.ok();
    }));
    let heartbeat = next(&mut sim, is_heartbeat).await;
    assert_eq!(
        (heartbeat.header.system_id, heartbeat.header.component_id),
        (1, 1)
    );
    // The udpin side now knows the firmware's address and can answer.
    let mut simulator = FrameEncoder::new(1, 51);
    sim.sender()
        .send(&simulator.encode(&hil_sensor(4_000)))
        .unwrap();
    next(&mut sim, |m| {
        matches!(m, MavMessage::HIL_ACTUATOR_CONTROLS(_))
    })
    .await;
    stop.send(()).unwrap();
    runner.await.unwrap().unwrap();
}
