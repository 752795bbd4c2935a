//! Lockstep over real sockets on port 0: PX4's TCP scheme (the simulator listens, the firmware connects
//! and says HEARTBEAT) and UDP; a firmware that reconnects gets a reset vehicle and a fresh clock; a
//! stranger's garbage, a silent extra connection or a second firmware while the first is alive do not.

mod common;

use common::{Peer, fresh_clock, iris_config, open, open_firmware_link, px4_steps, start};
use hil_server::Speed;
use protocol::mapping::{self, FIELDS_RESET, HeartbeatKind};

const PERIOD_US: u64 = 4000;

#[tokio::test]
async fn lockstep_over_tcp_and_a_reconnect_restarts_the_clock() {
    let mut config = iris_config();
    config.speed = Speed::Max;
    let listener = open_firmware_link("tcpin:127.0.0.1:0").await;
    let port = listener.local_addr().expect("bound").port();
    let server = start(config, listener, Vec::new());

    // PX4 says HEARTBEAT as it connects: that, not the connection, makes it the firmware.
    let mut firmware = Peer::connect_firmware(&format!("tcpout:127.0.0.1:{port}")).await;
    let first = fresh_clock(&mut firmware, PERIOD_US).await;
    let before = px4_steps(&mut firmware, first.time_usec, PERIOD_US, 100).await;
    assert!(before >= 100 * PERIOD_US);
    drop(firmware);

    // PX4 restarted: a new connection, a fresh clock from one period, the reset bit set.
    let mut firmware = Peer::connect_firmware(&format!("tcpout:127.0.0.1:{port}")).await;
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
    let socket = open_firmware_link("udpin:127.0.0.1:0").await;
    let port = socket.local_addr().expect("bound").port();
    let server = start(config, socket, Vec::new());

    // Over UDP the firmware speaks first (the server then knows where to send).
    let mut firmware = Peer::firmware(open(&format!("udpout:127.0.0.1:{port}")).await);
    firmware.heartbeat();
    let first = fresh_clock(&mut firmware, PERIOD_US).await;
    let before = px4_steps(&mut firmware, first.time_usec, PERIOD_US, 100).await;
    assert!(before >= 100 * PERIOD_US);

    // A restarted firmware, from a new port, while the old one was heard a moment ago: held, and taken on
    // once the old one has been silent for LINK_LOSS.
    let mut restarted_firmware = Peer::firmware(open(&format!("udpout:127.0.0.1:{port}")).await);
    restarted_firmware.heartbeat();
    drop(firmware);
    let restarted = fresh_clock(&mut restarted_firmware, PERIOD_US).await;
    px4_steps(&mut restarted_firmware, restarted.time_usec, PERIOD_US, 50).await;

    let summary = server.stop().await;
    assert_eq!(summary.faults.reconnects, 1);
    assert_eq!(summary.links[0].stats.crc_errors, 0);
    assert_eq!(summary.faults.peers_refused, 1, "held, then taken on");
}

#[tokio::test]
async fn strangers_on_the_firmware_port_never_reset_the_flight() {
    for scheme in ["udp", "tcp"] {
        let mut config = iris_config();
        config.speed = Speed::Max;
        let link = open_firmware_link(&format!("{scheme}in:127.0.0.1:0")).await;
        let port = link.local_addr().expect("bound").port();
        let server = start(config, link, Vec::new());
        let mut firmware = speaking_firmware(scheme, port).await;
        let first = fresh_clock(&mut firmware, PERIOD_US).await;
        let mut time_usec = px4_steps(&mut firmware, first.time_usec, PERIOD_US, 50).await;

        // A datagram or connection of garbage, a frame whose id the dialect lacks, a silent connection,
        // and a second firmware's HEARTBEAT, while the firmware answers.
        let mut strangers = Vec::new();
        for bytes in [
            b"\xfd\x10\x00garbage garbage".to_vec(),
            mavlink_frame_with_unknown_id(),
            Vec::new(),
        ] {
            strangers.push(stranger(scheme, port, &bytes).await);
        }
        let second = speaking_firmware(scheme, port).await;
        time_usec = px4_steps(&mut firmware, time_usec, PERIOD_US, 200).await;
        assert!(
            time_usec > 250 * PERIOD_US,
            "the clock went on: {time_usec}"
        );

        let summary = server.stop().await;
        assert_eq!(summary.faults.reconnects, 0, "{scheme}: {summary}");
        assert!(summary.faults.peers_refused >= 1, "{scheme}: {summary}");
        drop((strangers, second));
    }
}

/// A firmware on `<scheme>out` to `port` that has said HEARTBEAT.
async fn speaking_firmware(scheme: &str, port: u16) -> Peer {
    let address = format!("{scheme}out:127.0.0.1:{port}");
    if scheme == "tcp" {
        return Peer::connect_firmware(&address).await;
    }
    let mut firmware = Peer::firmware(open(&address).await);
    firmware.heartbeat();
    firmware
}

/// A heartbeat frame relabelled as message 0x1234, which the common dialect lacks.
fn mavlink_frame_with_unknown_id() -> Vec<u8> {
    let heartbeat = mapping::heartbeat(HeartbeatKind::Quadrotor { armed: false });
    let mut raw = protocol::FrameEncoder::new(1, 1)
        .encode(&heartbeat)
        .raw
        .to_vec();
    raw[7..10].copy_from_slice(&[0x34, 0x12, 0x00]);
    raw
}

/// Sends `bytes` to the firmware port from a socket of its own (a TCP connection stays open, silent after
/// them); returns the socket.
async fn stranger(scheme: &str, port: u16, bytes: &[u8]) -> Box<dyn std::any::Any + Send> {
    if scheme == "udp" {
        let socket = tokio::net::UdpSocket::bind("127.0.0.1:0")
            .await
            .expect("bind");
        socket
            .send_to(bytes, ("127.0.0.1", port))
            .await
            .expect("send");
        Box::new(socket)
    } else {
        use tokio::io::AsyncWriteExt;
        let mut stream = tokio::net::TcpStream::connect(("127.0.0.1", port))
            .await
            .expect("connect");
        stream.write_all(bytes).await.expect("write");
        Box::new(stream)
    }
}
