//! Lockstep over real sockets on port 0: PX4's TCP scheme (the simulator listens, the firmware connects)
//! and UDP; a firmware that reconnects gets a reset vehicle and a fresh clock.

mod common;

use common::{Peer, fresh_clock, iris_config, open, px4_steps, start};
use hil_server::Speed;
use protocol::mapping::FIELDS_RESET;

const PERIOD_US: u64 = 4000;

#[tokio::test]
async fn lockstep_over_tcp_and_a_reconnect_restarts_the_clock() {
    let mut config = iris_config();
    config.speed = Speed::Max;
    let listener = open("tcpin:127.0.0.1:0").await;
    let port = listener.local_addr().expect("bound").port();
    let server = start(config, listener, Vec::new());

    let mut firmware = Peer::firmware(open(&format!("tcpout:127.0.0.1:{port}")).await);
    let first = fresh_clock(&mut firmware, PERIOD_US).await;
    let before = px4_steps(&mut firmware, first.time_usec, PERIOD_US, 100).await;
    assert!(before >= 100 * PERIOD_US);
    drop(firmware);

    // PX4 restarted: a new connection, a fresh clock from one period, the reset bit set.
    let mut firmware = Peer::firmware(open(&format!("tcpout:127.0.0.1:{port}")).await);
    let restarted = fresh_clock(&mut firmware, PERIOD_US).await;
    assert_ne!(restarted.fields_updated.bits() & FIELDS_RESET, 0);
    let after = px4_steps(&mut firmware, restarted.time_usec, PERIOD_US, 50).await;

    let summary = server.stop().await;
    assert_eq!(summary.faults.reconnects, 1);
    assert!(
        summary.faults.firmware_lost >= 1,
        "the disconnect is reported"
    );
    // The run's simulated time spans both clocks.
    assert!(summary.sim_time_s * 1e6 >= (before + after) as f64 - 1.0);
}

#[tokio::test]
async fn lockstep_over_udp_and_a_new_peer_restarts_the_clock() {
    let mut config = iris_config();
    config.speed = Speed::Max;
    let socket = open("udpin:127.0.0.1:0").await;
    let port = socket.local_addr().expect("bound").port();
    let server = start(config, socket, Vec::new());

    // Over UDP the firmware speaks first (the server then knows where to send).
    let mut firmware = Peer::firmware(open(&format!("udpout:127.0.0.1:{port}")).await);
    firmware.heartbeat();
    let first = fresh_clock(&mut firmware, PERIOD_US).await;
    let before = px4_steps(&mut firmware, first.time_usec, PERIOD_US, 100).await;
    assert!(before >= 100 * PERIOD_US);

    let mut restarted_firmware = Peer::firmware(open(&format!("udpout:127.0.0.1:{port}")).await);
    restarted_firmware.heartbeat();
    drop(firmware);
    let restarted = fresh_clock(&mut restarted_firmware, PERIOD_US).await;
    px4_steps(&mut restarted_firmware, restarted.time_usec, PERIOD_US, 50).await;

    let summary = server.stop().await;
    assert_eq!(summary.faults.reconnects, 1);
    assert_eq!(summary.links[0].stats.crc_errors, 0);
}
