//! Link addresses, one syntax for every binary: `udpin:HOST:PORT`, `udpout:HOST:PORT`, `tcpin:HOST:PORT`,
//! `tcpout:HOST:PORT`, `serial:PATH:BAUD`.
//!
//! `in` listens (binds), `out` connects or sends to the given host. IPv6 hosts go in brackets
//! (`udpin:[::1]:14550`). A serial path may itself contain colons (`/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0`,
//! `COM3` on Windows): the baud rate is whatever follows the last colon.

use std::fmt;
use std::net::IpAddr;
use std::str::FromStr;

use thiserror::Error;

/// The accepted forms, quoted in every parse error.
pub const ACCEPTED_FORMS: &str = "udpin:HOST:PORT, udpout:HOST:PORT, tcpin:HOST:PORT, tcpout:HOST:PORT, \
serial:PATH:BAUD (e.g. tcpin:127.0.0.1:4560, udpout:127.0.0.1:14550, serial:/dev/ttyACM0:921600)";

/// Where a link goes.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Address {
    /// Bind a UDP socket and answer every peer that has sent to it (`udpin:HOST:PORT`).
    UdpIn {
        /// Local host or IP to bind.
        host: String,
        /// Local port (0 = any free port).
        port: u16,
    },
    /// Send UDP datagrams to a host that listens (`udpout:HOST:PORT`); its answers are received too.
    UdpOut {
        /// Remote host or IP.
        host: String,
        /// Remote port.
        port: u16,
    },
    /// Listen for TCP clients (`tcpin:HOST:PORT`); a new client is accepted after the old one drops.
    TcpIn {
        /// Local host or IP to bind.
        host: String,
        /// Local port (0 = any free port).
        port: u16,
    },
    /// Connect to a TCP server (`tcpout:HOST:PORT`), retrying until it answers and after it drops.
    TcpOut {
        /// Remote host or IP.
        host: String,
        /// Remote port.
        port: u16,
    },
    /// A serial device, 8N1 without flow control (`serial:PATH:BAUD`).
    Serial {
        /// Device path (`/dev/ttyACM0`, `COM3`).
        path: String,
        /// Baud rate.
        baud: u32,
    },
    /// One end of an in-process pair made by [`crate::link::Link::pair`] (displayed `in-process`, not
    /// parseable).
    InProcess,
}

/// Why a string is not a link address. The message lists [`ACCEPTED_FORMS`].
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("invalid link address `{input}`: {reason}; accepted forms: {ACCEPTED_FORMS}")]
pub struct AddressError {
    /// The string that was given.
    pub input: String,
    /// What is wrong with it.
    pub reason: String,
}

impl Address {
    /// True for a network address on the loopback interface (`127.0.0.0/8`, `::1`, `localhost`); false for
    /// other hosts, serial devices and in-process links. (Listeners are checked again after name resolution.)
    pub fn is_loopback(&self) -> bool {
        match self.host() {
            Some(host) => {
                host.eq_ignore_ascii_case("localhost")
                    || host.parse::<IpAddr>().is_ok_and(|ip| ip.is_loopback())
            }
            None => false,
        }
    }

    /// The host of a network address; `None` for serial.
    pub fn host(&self) -> Option<&str> {
        match self {
            Address::UdpIn { host, .. }
            | Address::UdpOut { host, .. }
            | Address::TcpIn { host, .. }
            | Address::TcpOut { host, .. } => Some(host),
            Address::Serial { .. } | Address::InProcess => None,
        }
    }

    /// The port of a network address; `None` for serial.
    pub fn port(&self) -> Option<u16> {
        match self {
            Address::UdpIn { port, .. }
            | Address::UdpOut { port, .. }
            | Address::TcpIn { port, .. }
            | Address::TcpOut { port, .. } => Some(*port),
            Address::Serial { .. } | Address::InProcess => None,
        }
    }

    fn scheme(&self) -> &'static str {
        match self {
            Address::UdpIn { .. } => "udpin",
            Address::UdpOut { .. } => "udpout",
            Address::TcpIn { .. } => "tcpin",
            Address::TcpOut { .. } => "tcpout",
            Address::Serial { .. } => "serial",
            Address::InProcess => "in-process",
        }
    }
}

impl fmt::Display for Address {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Address::Serial { path, baud } => write!(f, "serial:{path}:{baud}"),
            Address::InProcess => f.write_str("in-process"),
            _ => {
                let host = self.host().unwrap_or_default();
                let port = self.port().unwrap_or_default();
                if host.contains(':') {
                    write!(f, "{}:[{host}]:{port}", self.scheme())
                } else {
                    write!(f, "{}:{host}:{port}", self.scheme())
                }
            }
        }
    }
}

impl FromStr for Address {
    type Err = AddressError;

    fn from_str(input: &str) -> Result<Self, Self::Err> {
        let fail = |reason: String| AddressError {
            input: input.to_owned(),
            reason,
        };
        let Some((scheme, rest)) = input.split_once(':') else {
            return Err(fail("no `kind:` prefix".into()));
        };
        let make: fn(String, u16) -> Address = match scheme {
            "udpin" => |host, port| Address::UdpIn { host, port },
            "udpout" => |host, port| Address::UdpOut { host, port },
            "tcpin" => |host, port| Address::TcpIn { host, port },
            "tcpout" => |host, port| Address::TcpOut { host, port },
            "serial" => {
                let Some((path, baud)) = rest.rsplit_once(':') else {
                    return Err(fail("a serial address needs `:BAUD` after the path".into()));
                };
                if path.is_empty() {
                    return Err(fail("empty serial device path".into()));
                }
                let baud =
                    baud.parse::<u32>().ok().filter(|b| *b > 0).ok_or_else(|| {
                        fail(format!("baud rate `{baud}` is not a positive integer"))
                    })?;
                return Ok(Address::Serial {
                    path: path.to_owned(),
                    baud,
                });
            }
            "udp" | "tcp" => {
                return Err(fail(format!(
                    "`{scheme}:` is ambiguous: use `{scheme}in:` to listen or `{scheme}out:` to connect/send"
                )));
            }
            other => return Err(fail(format!("unknown kind `{other}`"))),
        };
        let Some((host, port)) = rest.rsplit_once(':') else {
            return Err(fail("missing `:PORT`".into()));
        };
        let host = match host.strip_prefix('[') {
            Some(inner) => inner
                .strip_suffix(']')
                .ok_or_else(|| fail("unclosed `[` in IPv6 host".into()))?,
            None if host.contains(':') => {
                return Err(fail(
                    "an IPv6 host must be written in brackets, e.g. [::1]".into(),
                ));
            }
            None => host,
        };
        if host.is_empty() {
            return Err(fail("empty host".into()));
        }
        let port = port
            .parse::<u16>()
            .map_err(|_| fail(format!("port `{port}` is not a number from 0 to 65535")))?;
        Ok(make(host.to_owned(), port))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_displays_every_kind() {
        for text in [
            "udpin:127.0.0.1:14550",
            "udpout:localhost:14550",
            "tcpin:127.0.0.1:4560",
            "tcpout:[::1]:4560",
            "serial:/dev/ttyACM0:921600",
            "serial:COM3:57600",
            "serial:/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0:115200",
        ] {
            let address: Address = text.parse().unwrap();
            assert_eq!(address.to_string(), text);
        }
        assert_eq!(
            "serial:/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0:115200".parse::<Address>(),
            Ok(Address::Serial {
                path: "/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0".into(),
                baud: 115_200
            })
        );
    }

    #[test]
    fn loopback_is_recognised() {
        let is_lo = |s: &str| s.parse::<Address>().unwrap().is_loopback();
        assert!(is_lo("udpin:127.0.0.1:0"));
        assert!(is_lo("tcpin:127.3.2.1:0"));
        assert!(is_lo("tcpin:[::1]:0"));
        assert!(is_lo("udpout:LocalHost:1"));
        assert!(!is_lo("udpin:0.0.0.0:14550"));
        assert!(!is_lo("tcpout:192.168.1.7:4560"));
        assert!(!is_lo("serial:/dev/ttyACM0:921600"));
    }

    #[test]
    fn bad_addresses_are_refused_with_the_accepted_forms_listed() {
        for (text, why) in [
            ("", "no `kind:` prefix"),
            ("127.0.0.1:14550", "unknown kind `127.0.0.1`"),
            ("udp:127.0.0.1:14550", "ambiguous"),
            ("tcp:127.0.0.1:4560", "ambiguous"),
            ("tcpin:127.0.0.1", "missing `:PORT`"),
            ("tcpin:127.0.0.1:70000", "port `70000`"),
            ("udpout::14550", "empty host"),
            ("udpin:::1:14550", "brackets"),
            ("udpin:[::1:14550", "unclosed"),
            ("serial:/dev/ttyACM0", "needs `:BAUD`"),
            ("serial:/dev/ttyACM0:fast", "baud rate `fast`"),
            ("serial:/dev/ttyACM0:0", "baud rate `0`"),
            ("serial::9600", "empty serial device path"),
        ] {
            let err = text.parse::<Address>().unwrap_err();
            let message = err.to_string();
            assert!(message.contains(why), "{text}: {message}");
            assert!(message.contains(&format!("`{text}`")), "{message}");
            for form in [
                "udpin:HOST:PORT",
                "udpout:HOST:PORT",
                "tcpin:HOST:PORT",
                "tcpout:HOST:PORT",
                "serial:PATH:BAUD",
            ] {
                assert!(message.contains(form), "{message}");
            }
        }
    }
}
