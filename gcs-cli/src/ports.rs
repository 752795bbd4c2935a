//! Loopback ports to hand to a child process that will bind them.
//!
//! A port found with `bind(…:0)` and released comes from the kernel's ephemeral range, and the kernel hands
//! it out again to the next socket that connects or sends without binding (another run's server, a
//! firmware's UDP socket) — before the child has bound it. These ports come from below that range instead,
//! from a cursor this process advances, so neither the kernel nor a second caller in this process takes the
//! same port in the meantime. Each is checked free when it is handed out.

use std::io;
use std::net::{Ipv4Addr, TcpListener, UdpSocket};
use std::sync::atomic::{AtomicU32, Ordering};

/// The lowest port handed out (clear of the well-known and most registered services' ports).
const LOWEST_PORT: u16 = 10_000;
/// Where Linux keeps the ephemeral range (`low high`).
const EPHEMERAL_RANGE_FILE: &str = "/proc/sys/net/ipv4/ip_local_port_range";
/// The ephemeral range's low end where the file cannot be read (Linux's default).
const DEFAULT_EPHEMERAL_LOW: u16 = 32_768;
/// Ports tried before giving up.
const ATTEMPTS: u32 = 1_000;

/// How many ports this process has handed out or found taken.
static CURSOR: AtomicU32 = AtomicU32::new(0);

/// A UDP port on 127.0.0.1, free now and handed out once by this process.
pub fn free_udp_port() -> io::Result<u16> {
    free_port(|port| {
        Ok(UdpSocket::bind((Ipv4Addr::LOCALHOST, port))?
            .local_addr()?
            .port())
    })
}

/// A TCP port on 127.0.0.1, free now and handed out once by this process.
pub fn free_tcp_port() -> io::Result<u16> {
    free_port(|port| {
        Ok(TcpListener::bind((Ipv4Addr::LOCALHOST, port))?
            .local_addr()?
            .port())
    })
}

/// The next port below the ephemeral range that `bind` (which returns the bound port) accepts; where that
/// range starts too low to leave room, whatever the kernel gives `bind(0)`.
fn free_port(bind: impl Fn(u16) -> io::Result<u16>) -> io::Result<u16> {
    let end = ephemeral_low();
    if end <= LOWEST_PORT {
        return bind(0);
    }
    let span = u32::from(end - LOWEST_PORT);
    // Processes start at different places, so two of them rarely walk the same ports.
    let start = std::process::id().wrapping_mul(7_919) % span;
    for _ in 0..ATTEMPTS.min(span) {
        let offset = CURSOR.fetch_add(1, Ordering::Relaxed);
        let port = LOWEST_PORT + ((start + offset) % span) as u16;
        if bind(port).is_ok() {
            return Ok(port);
        }
    }
    Err(io::Error::new(
        io::ErrorKind::AddrInUse,
        format!("no free port on 127.0.0.1 in {LOWEST_PORT}..{end} after {ATTEMPTS} tries"),
    ))
}

/// The low end of the kernel's ephemeral port range.
fn ephemeral_low() -> u16 {
    std::fs::read_to_string(EPHEMERAL_RANGE_FILE)
        .ok()
        .and_then(|range| range.split_whitespace().next()?.parse().ok())
        .unwrap_or(DEFAULT_EPHEMERAL_LOW)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ports_are_distinct_below_the_ephemeral_range_and_bindable() {
        let ports: Vec<u16> = (0..50).map(|_| free_udp_port().unwrap()).collect();
        let mut distinct = ports.clone();
        distinct.sort_unstable();
        distinct.dedup();
        assert_eq!(distinct.len(), ports.len(), "{ports:?}");
        let low = ephemeral_low();
        for &port in &ports {
            assert!(
                (LOWEST_PORT..low).contains(&port),
                "{port} outside {LOWEST_PORT}..{low}"
            );
            UdpSocket::bind((Ipv4Addr::LOCALHOST, port)).unwrap();
        }
        let tcp = free_tcp_port().unwrap();
        assert!(!ports.contains(&tcp), "{tcp} handed out twice");
        TcpListener::bind((Ipv4Addr::LOCALHOST, tcp)).unwrap();
    }

    #[test]
    fn taken_ports_are_skipped_and_none_free_is_an_error() {
        let tried = std::cell::RefCell::new(Vec::new());
        let port = free_port(|port| {
            tried.borrow_mut().push(port);
            match tried.borrow().len() {
                1..=3 => Err(io::ErrorKind::AddrInUse.into()),
                _ => Ok(port),
            }
        })
        .unwrap();
        assert_eq!(tried.borrow().len(), 4);
        assert_eq!(tried.borrow()[3], port);
        assert!(!tried.borrow()[..3].contains(&port));

        let err = free_port(|_| Err(io::ErrorKind::AddrInUse.into())).unwrap_err();
        assert!(
            err.to_string().contains("no free port on 127.0.0.1"),
            "{err}"
        );
    }
}
