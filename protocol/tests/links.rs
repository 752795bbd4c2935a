//! Every link kind carries frames both ways; bad addresses, missing devices and taken ports are reported by
//! name. All sockets bind port 0 on loopback. Timeouts here only guard against hangs.

use std::io::{Read, Write};
use std::sync::Arc;
use std::time::{Duration, Instant};

use protocol::common::{ENCAPSULATED_DATA_DATA, MavMessage};
use protocol::link::PeerPolicy;
use protocol::link::serial::BUCKET_BYTES;
use protocol::mapping::{self, HeartbeatKind};
use protocol::{
    Address, Frame, FrameEncoder, FrameParser, Link, LinkError, LinkEvent, LinkOptions, LinkStats,
};
use serialport::{SerialPort, TTYPort};

const HANG_GUARD: Duration = Duration::from_secs(20);

fn address(text: &str) -> Address {
    text.parse().unwrap()
}

async fn open(text: &str) -> Link {
    Link::open(&address(text), &LinkOptions::default())
        .await
        .unwrap()
}

fn heartbeat(system_id: u8) -> Frame {
    FrameEncoder::new(system_id, 1).encode(&mapping::heartbeat(HeartbeatKind::GroundStation))
}

/// The next event, with a guard against hanging forever.
async fn next(link: &mut Link) -> LinkEvent {
    tokio::time::timeout(HANG_GUARD, link.recv())
        .await
        .expect("link event within the hang guard")
        .expect("link still open")
}

/// The next frame, skipping peer events.
async fn next_frame(link: &mut Link) -> Frame {
    loop {
        if let LinkEvent::Frame(frame) = next(link).await {
            return *frame;
        }
    }
}

async fn expect_connected(link: &mut Link) -> String {
    match next(link).await {
        LinkEvent::Connected { peer } => peer,
        other => panic!("expected Connected, got {other:?}"),
    }
}

#[tokio::test]
async fn udpin_answers_every_peer_that_spoke() {
    let mut server = open("udpin:127.0.0.1:0").await;
    let port = server.local_addr().unwrap().port();
    assert_ne!(port, 0);
    let mut clients = [
        open(&format!("udpout:127.0.0.1:{port}")).await,
        open(&format!("udpout:127.0.0.1:{port}")).await,
        open(&format!("udpout:localhost:{port}")).await,
    ];
    for (i, client) in clients.iter().enumerate() {
        client.sender().send(&heartbeat(10 + i as u8)).unwrap();
        let peer = expect_connected(&mut server).await;
        assert_eq!(peer, client.local_addr().unwrap().to_string());
        assert_eq!(
            next_frame(&mut server).await.header.system_id,
            10 + i as u32
        );
    }
    let reply = heartbeat(1);
    server.sender().send(&reply).unwrap();
    for client in &mut clients {
        expect_connected(client).await; // the server's first datagram
        assert_eq!(next_frame(client).await.raw, reply.raw);
        assert_eq!(client.stats().snapshot().frames_in, 1);
    }
    let stats = server.stats().snapshot();
    assert_eq!(
        (stats.frames_in, stats.frames_out, stats.crc_errors),
        (3, 1, 0)
    );
}

#[tokio::test]
async fn a_udp_sender_of_garbage_is_counted_but_never_becomes_a_peer() {
    let mut server = open("udpin:127.0.0.1:0").await;
    let port = server.local_addr().unwrap().port();
    let stray = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    stray
        .send_to(b"\xfdnot a frame at all", ("127.0.0.1", port))
        .unwrap();
    let mut truncated = heartbeat(7).raw.to_vec();
    truncated.truncate(9);
    stray.send_to(&truncated, ("127.0.0.1", port)).unwrap();
    // A real sender afterwards: its Connected is the first event, the stray one never came.
    let client = open(&format!("udpout:127.0.0.1:{port}")).await;
    client.sender().send(&heartbeat(10)).unwrap();
    let peer = expect_connected(&mut server).await;
    assert_eq!(peer, client.local_addr().unwrap().to_string());
    assert_eq!(next_frame(&mut server).await.header.system_id, 10);
    // Replies go to the real peer only: once it has the reply, a datagram to the stray sender (sent in the
    // same pass over the peers) would be waiting too.
    let mut client = client;
    server.sender().send(&heartbeat(1)).unwrap();
    expect_connected(&mut client).await;
    assert_eq!(next_frame(&mut client).await.header.system_id, 1);
    stray.set_nonblocking(true).unwrap();
    let mut buffer = [0; 64];
    assert!(
        stray.recv(&mut buffer).is_err(),
        "nothing sent to the stray sender"
    );
    let stats = server.stats().snapshot();
    assert_eq!(stats.frames_in, 1);
    assert_eq!(stats.bytes_skipped, 19 + 9, "{stats:?}");
}

#[tokio::test]
async fn tcpin_serves_a_client_that_reconnects() {
    let mut server = open("tcpin:127.0.0.1:0").await;
    let port = server.local_addr().unwrap().port();
    for round in 0..3u8 {
        let mut client = open(&format!("tcpout:127.0.0.1:{port}")).await;
        let client_peer = expect_connected(&mut client).await;
        assert_eq!(client_peer, format!("127.0.0.1:{port}"));
        expect_connected(&mut server).await;

        client.sender().send(&heartbeat(20 + round)).unwrap();
        assert_eq!(
            next_frame(&mut server).await.header.system_id,
            u32::from(20 + round)
        );
        let reply = heartbeat(1);
        server.sender().send(&reply).unwrap();
        assert_eq!(next_frame(&mut client).await.raw, reply.raw);

        drop(client);
        assert!(
            matches!(next(&mut server).await, LinkEvent::Disconnected { .. }),
            "round {round}"
        );
    }
    let stats = server.stats().snapshot();
    assert_eq!((stats.frames_in, stats.frames_out), (3, 3));
}

#[tokio::test]
async fn tcpout_keeps_trying_until_the_server_listens() {
    // A port that was free a moment ago, with nobody listening now.
    let port = open("tcpin:127.0.0.1:0").await.local_addr().unwrap().port();
    let mut client = open(&format!("tcpout:127.0.0.1:{port}")).await;
    // Several attempts fail while nothing listens.
    tokio::time::sleep(protocol::link::tcp::RECONNECT_INTERVAL * 3).await;
    let mut server = open(&format!("tcpin:127.0.0.1:{port}")).await;
    expect_connected(&mut client).await;
    expect_connected(&mut server).await;
    server.sender().send(&heartbeat(1)).unwrap();
    assert_eq!(next_frame(&mut client).await.header.system_id, 1);
}

#[tokio::test]
async fn frames_sent_before_a_tcp_client_connects_are_counted_unsent() {
    let server = open("tcpin:127.0.0.1:0").await;
    server.sender().send(&heartbeat(1)).unwrap();
    let stats = server.stats();
    tokio::time::timeout(HANG_GUARD, async {
        while stats.snapshot().frames_unsent == 0 {
            tokio::task::yield_now().await;
        }
    })
    .await
    .unwrap();
}

#[tokio::test]
async fn in_process_pair_carries_frames_both_ways_and_closes() {
    let (mut a, mut b) = Link::pair();
    assert_eq!(a.address().to_string(), "in-process");
    let frame = heartbeat(3);
    a.sender().send(&frame).unwrap();
    assert_eq!(next_frame(&mut b).await, frame);
    b.sender().send(&heartbeat(4)).unwrap();
    assert_eq!(next_frame(&mut a).await.header.system_id, 4);
    assert_eq!(a.stats().snapshot().frames_out, 1);
    assert_eq!(b.stats().snapshot().frames_in, 1);
    drop(a);
    assert!(
        b.recv().await.is_none(),
        "closed once the other end is gone"
    );
    assert!(matches!(
        b.sender().send(&frame),
        Err(LinkError::Closed { .. })
    ));
}

#[tokio::test]
async fn a_port_in_use_is_named() {
    for kind in ["tcpin", "udpin"] {
        let first = open(&format!("{kind}:127.0.0.1:0")).await;
        let port = first.local_addr().unwrap().port();
        let error = Link::open(
            &address(&format!("{kind}:127.0.0.1:{port}")),
            &LinkOptions::default(),
        )
        .await
        .unwrap_err();
        assert!(
            matches!(error, LinkError::PortInUse { port: p, .. } if p == port),
            "{error:?}"
        );
        assert!(
            error.to_string().contains(&format!("port {port} in use")),
            "{error}"
        );
    }
}

#[tokio::test]
async fn non_loopback_binds_are_refused_unless_allowed() {
    for text in [
        "udpin:0.0.0.0:0",
        "tcpin:0.0.0.0:0",
        "udpout:192.0.2.1:14550",
    ] {
        let error = Link::open(&address(text), &LinkOptions::default())
            .await
            .unwrap_err();
        assert!(
            matches!(error, LinkError::NonLoopbackBind { .. }),
            "{error:?}"
        );
        assert!(error.to_string().contains(text), "{error}");
    }
}

#[tokio::test]
async fn a_missing_serial_device_is_named() {
    let path = "/dev/ttyHIL-bench-does-not-exist";
    let error = Link::open(
        &address(&format!("serial:{path}:57600")),
        &LinkOptions::default(),
    )
    .await
    .unwrap_err();
    assert!(
        matches!(error, LinkError::SerialNotFound { .. }),
        "{error:?}"
    );
    assert!(
        error
            .to_string()
            .contains(&format!("serial device {path} not found")),
        "{error}"
    );
}

/// A pty pair: the link opens the slave by path, the test drives the master.
fn pty() -> (TTYPort, String) {
    let (master, slave) = TTYPort::pair().expect("pty pair");
    let path = slave.name().expect("slave pty path");
    drop(slave); // the link opens it by path
    (master, path)
}

/// Reads frames from the master side until `count` arrived.
fn read_frames(master: &mut TTYPort, count: usize) -> Vec<Frame> {
    let mut parser = FrameParser::new(Arc::new(LinkStats::new()));
    let mut frames = Vec::new();
    let mut buffer = [0; 512];
    let start = Instant::now();
    while frames.len() < count {
        assert!(
            start.elapsed() < HANG_GUARD,
            "frames from the link within the hang guard"
        );
        match master.read(&mut buffer) {
            Ok(len) => parser.push(&buffer[..len], &mut frames),
            Err(error) if error.kind() == std::io::ErrorKind::TimedOut => {}
            Err(error) => panic!("pty read: {error}"),
        }
    }
    frames
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serial_carries_frames_both_ways_over_a_pty() {
    let (mut master, path) = pty();
    let mut link = open(&format!("serial:{path}:115200")).await;
    assert_eq!(expect_connected(&mut link).await, path);

    let from_board = heartbeat(1);
    master.write_all(&from_board.raw).unwrap();
    assert_eq!(next_frame(&mut link).await, from_board);

    let to_board: Vec<Frame> = (0..5).map(|i| heartbeat(100 + i)).collect();
    for frame in &to_board {
        link.sender().send(frame).unwrap();
    }
    let received = tokio::task::spawn_blocking(move || read_frames(&mut master, 5))
        .await
        .unwrap();
    assert_eq!(received, to_board);
    let stats = link.stats().snapshot();
    assert_eq!(
        (stats.frames_in, stats.frames_out, stats.crc_errors),
        (1, 5, 0)
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn serial_busy_device_is_named() {
    let (_master, path) = pty();
    let _first = open(&format!("serial:{path}:57600")).await;
    let error = Link::open(
        &address(&format!("serial:{path}:57600")),
        &LinkOptions::default(),
    )
    .await
    .unwrap_err();
    assert!(matches!(error, LinkError::SerialBusy { .. }), "{error:?}");
    assert!(
        error.to_string().contains(&path) && error.to_string().contains("ground station"),
        "{error}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bandwidth_model_limits_a_pty_to_the_baud_rate() {
    const BAUD: u32 = 9600;
    let rate_bytes_per_s = f64::from(BAUD) / 10.0;
    let (mut master, path) = pty();
    let before_open = Instant::now();
    let options = LinkOptions {
        bandwidth_model: true,
        ..LinkOptions::default()
    };
    let link = Link::open(&address(&format!("serial:{path}:{BAUD}")), &options)
        .await
        .unwrap();
    // Far more than the line carries in the observation window: 60 HIL_SENSOR frames, ~4.6 kB.
    let imu = vehicle_model::sensors::ImuSample {
        time_s: 0.0,
        accel_frd_m_s2: nalgebra::Vector3::new(0.1, 0.2, -9.8),
        gyro_frd_rad_s: nalgebra::Vector3::new(0.01, 0.02, 0.03),
    };
    let mut encoder = FrameEncoder::new(1, 51);
    let frames: Vec<Frame> = (0..60)
        .map(|i| encoder.encode(&mapping::hil_sensor(i * 4000, &imu, None, None, 0, false)))
        .collect();
    let offered: usize = frames.iter().map(|f| f.raw.len()).sum();
    assert!(offered > 4 * BUCKET_BYTES);
    for frame in &frames {
        link.sender().send(frame).unwrap();
    }
    // Count what arrives over a window; every reading must respect the model's bound, whatever the speed
    // of this machine: bytes ≤ bucket + rate × time since (before) the link opened.
    let (received, samples) = tokio::task::spawn_blocking(move || {
        let mut parser = FrameParser::new(Arc::new(LinkStats::new()));
        let mut out = Vec::new();
        let mut total = 0usize;
        let mut samples = Vec::new();
        let mut buffer = [0; 512];
        let window = Duration::from_millis(1500);
        let start = Instant::now();
        while start.elapsed() < window || out.is_empty() {
            assert!(start.elapsed() < HANG_GUARD, "some bytes arrive");
            match master.read(&mut buffer) {
                Ok(len) => {
                    total += len;
                    samples.push((before_open.elapsed().as_secs_f64(), total));
                    parser.push(&buffer[..len], &mut out);
                }
                Err(error) if error.kind() == std::io::ErrorKind::TimedOut => {}
                Err(error) => panic!("pty read: {error}"),
            }
        }
        assert_eq!(
            parser.stats().snapshot().crc_errors,
            0,
            "paced frames arrive intact"
        );
        (out, samples)
    })
    .await
    .unwrap();
    for (elapsed_s, total) in &samples {
        let bound = BUCKET_BYTES as f64 + rate_bytes_per_s * elapsed_s;
        assert!(
            (*total as f64) <= bound,
            "{total} bytes after {elapsed_s:.3} s exceeds the model's {bound:.0}"
        );
    }
    assert!(!received.is_empty());
    assert_eq!(
        received[..],
        frames[..received.len()],
        "frames arrive whole and in order"
    );
    drop(link);
}

#[test]
fn message_reexports_are_usable() {
    // The crate re-exports the dialect, so dependants need no direct `mavlink` path.
    let message: MavMessage = mapping::heartbeat(HeartbeatKind::Simulator);
    assert_eq!(
        Frame::encode(protocol::MavHeader::default(), &message).msg_id,
        0
    );
}

/// A link on `text` with `policy`.
async fn open_with(text: &str, policy: PeerPolicy) -> Link {
    let options = LinkOptions {
        peers: policy,
        ..LinkOptions::default()
    };
    Link::open(&address(text), &options).await.unwrap()
}

/// How long a firmware counts as alive in these tests.
const ALIVE: Duration = Duration::from_millis(300);

fn firmware_heartbeat(system_id: u8) -> Frame {
    FrameEncoder::new(system_id, 1).encode(&mapping::heartbeat(HeartbeatKind::Quadrotor {
        armed: false,
    }))
}

/// Waits until `socket` (non-blocking off) has a datagram, or gives up after `wait`.
fn datagram(socket: &std::net::UdpSocket, wait: Duration) -> Option<Vec<u8>> {
    socket.set_read_timeout(Some(wait)).unwrap();
    let mut buffer = [0; 2048];
    socket
        .recv(&mut buffer)
        .ok()
        .map(|len| buffer[..len].to_vec())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_udp_firmware_link_is_taken_over_only_by_a_firmware_once_the_first_falls_silent() {
    let mut server = open_with("udpin:127.0.0.1:0", PeerPolicy::Firmware { alive: ALIVE }).await;
    let port = server.local_addr().unwrap().port();
    let socket = || {
        let socket = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        socket.connect(("127.0.0.1", port)).unwrap();
        socket
    };
    // A stranger's garbage, a frame with an id the dialect lacks ending where its datagram ends, and a
    // ground station's heartbeat make no firmware.
    let stranger = socket();
    let mut unknown = heartbeat(9).raw.to_vec();
    unknown[7..10].copy_from_slice(&[0x34, 0x12, 0x00]);
    for bytes in [
        b"\xfd\x09garbage".to_vec(),
        unknown,
        heartbeat(9).raw.to_vec(),
    ] {
        stranger.send(&bytes).unwrap();
    }
    let (first, second) = (socket(), socket());
    first.send(&firmware_heartbeat(1).raw).unwrap();
    assert_eq!(
        expect_connected(&mut server).await,
        first.local_addr().unwrap().to_string(),
        "the stranger's datagrams came first and made no peer"
    );
    assert_eq!(next_frame(&mut server).await.header.system_id, 1);
    // A second firmware while the first is alive is held, and reported.
    second.send(&firmware_heartbeat(2).raw).unwrap();
    match next(&mut server).await {
        LinkEvent::Refused { peer, reason } => {
            assert_eq!(peer, second.local_addr().unwrap().to_string());
            assert!(reason.to_string().starts_with("held"), "{reason}");
        }
        other => panic!("expected Refused, got {other:?}"),
    }
    server.sender().send(&heartbeat(51)).unwrap();
    assert!(
        datagram(&first, HANG_GUARD).is_some(),
        "the firmware is served"
    );
    assert_eq!(datagram(&second, ALIVE / 3), None, "the held one is not");
    assert_eq!(datagram(&stranger, ALIVE / 3), None, "nor the stranger");
    // The first falls silent: the held one takes over without having to speak again.
    assert_eq!(
        expect_connected(&mut server).await,
        second.local_addr().unwrap().to_string()
    );
    server.sender().send(&heartbeat(51)).unwrap();
    assert!(datagram(&second, HANG_GUARD).is_some());
    let stats = server.stats().snapshot();
    // Refused: the unknown-id frame, the ground station's heartbeat and the held firmware's.
    assert_eq!(
        (stats.peers_refused, stats.frames_refused),
        (1, 3),
        "{stats:?}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_tcp_firmware_link_holds_other_connections_while_its_firmware_lives() {
    let mut server = open_with("tcpin:127.0.0.1:0", PeerPolicy::Firmware { alive: ALIVE }).await;
    let port = server.local_addr().unwrap().port();
    let connect = || std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
    let mut first = connect();
    // Connected is reported only when the connection speaks like a firmware.
    first.write_all(&firmware_heartbeat(1).raw).unwrap();
    expect_connected(&mut server).await;
    assert_eq!(next_frame(&mut server).await.header.system_id, 1);
    // A silent second connection, and one that speaks once (PX4 sends one HEARTBEAT as it connects).
    let silent = connect();
    assert!(matches!(next(&mut server).await, LinkEvent::Refused { .. }));
    let mut speaker = connect();
    assert!(matches!(next(&mut server).await, LinkEvent::Refused { .. }));
    speaker.write_all(&firmware_heartbeat(2).raw).unwrap();
    // Only the firmware is written to.
    first.write_all(&firmware_heartbeat(1).raw).unwrap();
    assert_eq!(next_frame(&mut server).await.header.system_id, 1);
    server.sender().send(&heartbeat(51)).unwrap();
    first.set_read_timeout(Some(HANG_GUARD)).unwrap();
    let mut buffer = [0; 64];
    assert!(first.read(&mut buffer).unwrap() > 0);
    for held in [&silent, &speaker] {
        held.set_nonblocking(true).unwrap();
        assert!(
            (&*held).read(&mut buffer).is_err(),
            "nothing for a held connection"
        );
    }
    // The firmware's connection closes: the one that spoke takes over at once.
    drop(first);
    assert!(matches!(
        next(&mut server).await,
        LinkEvent::Disconnected { .. }
    ));
    assert_eq!(
        expect_connected(&mut server).await,
        speaker.local_addr().unwrap().to_string()
    );
    server.sender().send(&heartbeat(51)).unwrap();
    speaker.set_nonblocking(false).unwrap();
    speaker.set_read_timeout(Some(HANG_GUARD)).unwrap();
    assert!(speaker.read(&mut buffer).unwrap() > 0);
    assert_eq!(server.stats().snapshot().peers_refused, 2);
}

#[tokio::test]
async fn udpout_hears_only_the_host_it_sends_to() {
    let host = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let port = host.local_addr().unwrap().port();
    let mut link = open(&format!("udpout:127.0.0.1:{port}")).await;
    let local = link.local_addr().unwrap();
    let stranger = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    stranger.send_to(&heartbeat(9).raw, local).unwrap();
    host.send_to(&heartbeat(7).raw, local).unwrap();
    expect_connected(&mut link).await;
    assert_eq!(next_frame(&mut link).await.header.system_id, 7);
    assert_eq!(
        link.stats().snapshot().bytes_in,
        heartbeat(7).raw.len() as u64
    );
}

/// Frames that the socket takes at once and frames queued behind a full one arrive as one ordered stream.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_tcp_client_that_reads_late_gets_every_frame_in_order() {
    let mut server = open("tcpin:127.0.0.1:0").await;
    let port = server.local_addr().unwrap().port();
    let late = socket2::Socket::new(socket2::Domain::IPV4, socket2::Type::STREAM, None).unwrap();
    late.set_recv_buffer_size(4096).unwrap();
    late.connect(&std::net::SocketAddr::from(([127, 0, 0, 1], port)).into())
        .unwrap();
    expect_connected(&mut server).await;
    // 1000 frames of 267 bytes, sent at once: more than the socket buffers hold (64 KiB to send and 4 KiB
    // to receive, doubled by the kernel), less than they and the writer's queue (256 KiB) hold. While the
    // client does not read, the first frames go straight to the socket, one in part, and the rest wait in
    // the queue; the client reads a tenth of a second later, well within the writer's stall timeout, so
    // none is dropped.
    const COUNT: u16 = 1000;
    let mut encoder = FrameEncoder::new(1, 1);
    for seqnr in 0..COUNT {
        let message = MavMessage::ENCAPSULATED_DATA(ENCAPSULATED_DATA_DATA {
            seqnr,
            data: [0xA5; 253],
        });
        server
            .sender()
            .send(&encoder.encode(&message))
            .expect("the link takes it");
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    let mut stream: std::net::TcpStream = late.into();
    stream.set_read_timeout(Some(HANG_GUARD)).unwrap();
    let received = tokio::task::spawn_blocking(move || {
        let mut parser = FrameParser::new(Arc::new(LinkStats::new()));
        let mut frames = Vec::new();
        let mut buffer = [0; 4096];
        while frames.len() < usize::from(COUNT) {
            let len = stream
                .read(&mut buffer)
                .expect("every frame within the hang guard");
            assert_ne!(len, 0, "the server closed after {} frames", frames.len());
            parser.push(&buffer[..len], &mut frames);
        }
        frames
    })
    .await
    .unwrap();
    let order: Vec<u16> = received
        .iter()
        .map(|frame| match &frame.message {
            Some(MavMessage::ENCAPSULATED_DATA(data)) => data.seqnr,
            other => panic!("not the frames sent: {other:?}"),
        })
        .collect();
    assert_eq!(order, (0..COUNT).collect::<Vec<_>>());
    assert_eq!(server.stats().snapshot().frames_unsent, 0);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_tcp_ground_station_that_stops_reading_is_dropped_and_the_others_go_on() {
    let mut server = open("tcpin:127.0.0.1:0").await;
    let port = server.local_addr().unwrap().port();
    // A reader, and a client with a small receive buffer that never reads.
    let reader = std::net::TcpStream::connect(("127.0.0.1", port)).unwrap();
    expect_connected(&mut server).await;
    let stuck = socket2::Socket::new(socket2::Domain::IPV4, socket2::Type::STREAM, None).unwrap();
    stuck.set_recv_buffer_size(4096).unwrap();
    stuck
        .connect(&std::net::SocketAddr::from(([127, 0, 0, 1], port)).into())
        .unwrap();
    expect_connected(&mut server).await;
    let counted = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let reading = {
        let counted = counted.clone();
        std::thread::spawn(move || {
            let mut reader = reader;
            let mut buffer = [0; 65536];
            while let Ok(len) = reader.read(&mut buffer) {
                if len == 0 {
                    break;
                }
                counted.fetch_add(len as u64, std::sync::atomic::Ordering::Relaxed);
            }
        })
    };
    let frame = heartbeat(1);
    let mut sent = 0u64;
    let dropped = tokio::time::timeout(HANG_GUARD, async {
        loop {
            for _ in 0..64 {
                if server.sender().send(&frame).is_ok() {
                    sent += 1;
                }
            }
            match tokio::time::timeout(Duration::from_millis(1), server.recv()).await {
                Ok(Some(LinkEvent::Refused { reason, .. })) => return reason,
                Ok(other) => panic!("unexpected {other:?}"),
                Err(_) => {}
            }
        }
    })
    .await
    .expect("the stuck client is dropped");
    assert_eq!(dropped, protocol::link::Refusal::Stalled);
    assert!(matches!(
        next(&mut server).await,
        LinkEvent::Disconnected { .. }
    ));
    // The reader got everything queued for it up to here.
    let expected = (frame.raw.len() as u64) * sent;
    tokio::time::timeout(HANG_GUARD, async {
        while counted.load(std::sync::atomic::Ordering::Relaxed) < expected {
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    })
    .await
    .expect("the reading client received every frame");
    drop(server);
    reading.join().unwrap();
    drop(stuck);
}
