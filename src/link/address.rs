//! Link addresses: the strings that name a transport, in the `mavlink` crates' (and MAVProxy's)
//! spelling, so that an integrator can paste the address they already use.
//!
//! | address | meaning |
//! |---|---|
//! | `udpin:HOST:PORT` | bind HOST:PORT and answer whoever sent the last datagram (PX4 SITL: `udpin:0.0.0.0:14540`); port 0 binds a free port |
//! | `udpout:HOST:PORT` | send to HOST:PORT from an ephemeral port, accept replies |
//! | `tcpout:HOST:PORT` | connect to a TCP server (ArduPilot SITL: `tcpout:127.0.0.1:5760`) |
//! | `serial:DEVICE:BAUD` | a UART (the Pixhawk's TELEM2 on a Jetson: `serial:/dev/ttyTHS1:921600`) |
//!
//! IPv6 hosts go in brackets: `udpout:[::1]:14550`. Parsing is pure; nothing is resolved or
//! opened here (see [`super::transport`]).

use std::fmt;
use std::str::FromStr;

/// Where and how the link reaches the autopilot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Address {
    /// Listen for UDP datagrams on `host:port`; replies go to the sender of the latest datagram.
    UdpIn { host: String, port: u16 },
    /// Send UDP datagrams to `host:port` from an ephemeral local port.
    UdpOut { host: String, port: u16 },
    /// Connect to a TCP server at `host:port`.
    TcpOut { host: String, port: u16 },
    /// A serial device at `baud` bits per second, 8N1, no flow control.
    Serial { device: String, baud: u32 },
}

/// Why an address string was not understood. Each variant names the offending part and the
/// address it came from, so that a config error points at the fix.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum AddressError {
    #[error("link address {address:?} has no scheme: expected udpin:HOST:PORT, udpout:HOST:PORT, tcpout:HOST:PORT or serial:DEVICE:BAUD")]
    MissingScheme { address: String },
    #[error("link address {address:?}: unknown scheme {scheme:?} (expected udpin, udpout, tcpout or serial)")]
    UnknownScheme { address: String, scheme: String },
    #[error("link address {address:?}: missing port (expected {scheme}:HOST:PORT)")]
    MissingPort { address: String, scheme: &'static str },
    #[error("link address {address:?}: port {port:?} is not a number in {min}..=65535")]
    BadPort { address: String, port: String, min: u16 },
    #[error("link address {address:?}: empty host (expected {scheme}:HOST:PORT, e.g. 127.0.0.1)")]
    MissingHost { address: String, scheme: &'static str },
    #[error("link address {address:?}: missing baud rate (expected serial:DEVICE:BAUD, e.g. serial:/dev/ttyTHS1:921600)")]
    MissingBaud { address: String },
    #[error("link address {address:?}: baud rate {baud:?} is not a positive integer")]
    BadBaud { address: String, baud: String },
    #[error("link address {address:?}: empty serial device (expected serial:DEVICE:BAUD)")]
    MissingDevice { address: String },
}

impl FromStr for Address {
    type Err = AddressError;

    /// Parses an address string (see the module docs for the forms).
    ///
    /// # Errors
    /// An [`AddressError`] naming the missing or malformed part.
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let address = s.trim();
        let owned = || address.to_string();
        let Some((scheme, rest)) = address.split_once(':') else {
            return Err(AddressError::MissingScheme { address: owned() });
        };
        match scheme {
            "udpin" => {
                // Port 0 is allowed when listening: the OS picks a free port (tests do this).
                let (host, port) = host_port(address, rest, "udpin", 0)?;
                Ok(Address::UdpIn { host, port })
            }
            "udpout" => {
                let (host, port) = host_port(address, rest, "udpout", 1)?;
                Ok(Address::UdpOut { host, port })
            }
            "tcpout" => {
                let (host, port) = host_port(address, rest, "tcpout", 1)?;
                Ok(Address::TcpOut { host, port })
            }
            "serial" => {
                let Some((device, baud)) = rest.rsplit_once(':') else {
                    return Err(AddressError::MissingBaud { address: owned() });
                };
                if device.is_empty() {
                    return Err(AddressError::MissingDevice { address: owned() });
                }
                if baud.is_empty() {
                    return Err(AddressError::MissingBaud { address: owned() });
                }
                match baud.parse::<u32>() {
                    Ok(b) if b > 0 => Ok(Address::Serial { device: device.to_string(), baud: b }),
                    _ => Err(AddressError::BadBaud { address: owned(), baud: baud.to_string() }),
                }
            }
            "" => Err(AddressError::MissingScheme { address: owned() }),
            other => Err(AddressError::UnknownScheme { address: owned(), scheme: other.to_string() }),
        }
    }
}

/// Splits `HOST:PORT` (HOST may be `[v6]`), checking the port is at least `min_port`.
fn host_port(
    address: &str,
    rest: &str,
    scheme: &'static str,
    min_port: u16,
) -> Result<(String, u16), AddressError> {
    let Some((host, port)) = rest.rsplit_once(':') else {
        return Err(AddressError::MissingPort { address: address.to_string(), scheme });
    };
    let host = host.strip_prefix('[').and_then(|h| h.strip_suffix(']')).unwrap_or(host);
    if host.is_empty() {
        return Err(AddressError::MissingHost { address: address.to_string(), scheme });
    }
    if port.is_empty() {
        return Err(AddressError::MissingPort { address: address.to_string(), scheme });
    }
    match port.parse::<u16>() {
        Ok(p) if p >= min_port => Ok((host.to_string(), p)),
        _ => Err(AddressError::BadPort { address: address.to_string(), port: port.to_string(), min: min_port }),
    }
}

impl fmt::Display for Address {
    /// Writes the address back in the form it parses from.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let hp = |f: &mut fmt::Formatter<'_>, scheme: &str, host: &str, port: u16| {
            if host.contains(':') {
                write!(f, "{scheme}:[{host}]:{port}")
            } else {
                write!(f, "{scheme}:{host}:{port}")
            }
        };
        match self {
            Address::UdpIn { host, port } => hp(f, "udpin", host, *port),
            Address::UdpOut { host, port } => hp(f, "udpout", host, *port),
            Address::TcpOut { host, port } => hp(f, "tcpout", host, *port),
            Address::Serial { device, baud } => write!(f, "serial:{device}:{baud}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(input: &str, expected: Result<Address, AddressError>) {
        assert_eq!(input.parse::<Address>(), expected, "input {input:?}");
        if let Ok(a) = &expected {
            // Display round-trips.
            assert_eq!(a.to_string().parse::<Address>().as_ref(), Ok(a), "round trip of {input:?}");
        }
    }

    fn s(x: &str) -> String {
        x.to_string()
    }

    #[test]
    fn valid_addresses() {
        check("udpin:0.0.0.0:14540", Ok(Address::UdpIn { host: s("0.0.0.0"), port: 14540 }));
        check("udpin:127.0.0.1:0", Ok(Address::UdpIn { host: s("127.0.0.1"), port: 0 }));
        check("udpout:localhost:14550", Ok(Address::UdpOut { host: s("localhost"), port: 14550 }));
        check("udpout:[::1]:14550", Ok(Address::UdpOut { host: s("::1"), port: 14550 }));
        check("tcpout:127.0.0.1:5760", Ok(Address::TcpOut { host: s("127.0.0.1"), port: 5760 }));
        check("serial:/dev/ttyTHS1:921600", Ok(Address::Serial { device: s("/dev/ttyTHS1"), baud: 921600 }));
        check("  serial:/dev/ttyACM0:57600\n", Ok(Address::Serial { device: s("/dev/ttyACM0"), baud: 57600 }));
    }

    #[test]
    fn invalid_addresses_name_the_problem() {
        let a = |x: &str| x.to_string();
        check("127.0.0.1:14540", Err(AddressError::UnknownScheme { address: a("127.0.0.1:14540"), scheme: a("127.0.0.1") }));
        check("localhost", Err(AddressError::MissingScheme { address: a("localhost") }));
        check(":1:2", Err(AddressError::MissingScheme { address: a(":1:2") }));
        check("udp:1.2.3.4:5", Err(AddressError::UnknownScheme { address: a("udp:1.2.3.4:5"), scheme: a("udp") }));
        check("udpin:1.2.3.4", Err(AddressError::MissingPort { address: a("udpin:1.2.3.4"), scheme: "udpin" }));
        check("udpin:1.2.3.4:", Err(AddressError::MissingPort { address: a("udpin:1.2.3.4:"), scheme: "udpin" }));
        check("udpout::14550", Err(AddressError::MissingHost { address: a("udpout::14550"), scheme: "udpout" }));
        check("udpout:h:0", Err(AddressError::BadPort { address: a("udpout:h:0"), port: a("0"), min: 1 }));
        check("tcpout:h:70000", Err(AddressError::BadPort { address: a("tcpout:h:70000"), port: a("70000"), min: 1 }));
        check("udpin:h:x1", Err(AddressError::BadPort { address: a("udpin:h:x1"), port: a("x1"), min: 0 }));
        check("serial:/dev/ttyS0", Err(AddressError::MissingBaud { address: a("serial:/dev/ttyS0") }));
        check("serial:/dev/ttyS0:", Err(AddressError::MissingBaud { address: a("serial:/dev/ttyS0:") }));
        check("serial::921600", Err(AddressError::MissingDevice { address: a("serial::921600") }));
        check("serial:/dev/ttyS0:fast", Err(AddressError::BadBaud { address: a("serial:/dev/ttyS0:fast"), baud: a("fast") }));
        check("serial:/dev/ttyS0:0", Err(AddressError::BadBaud { address: a("serial:/dev/ttyS0:0"), baud: a("0") }));
    }

    #[test]
    fn error_messages_are_readable() {
        let e = "serial:/dev/ttyS0".parse::<Address>().unwrap_err().to_string();
        assert!(e.contains("missing baud rate") && e.contains("serial:DEVICE:BAUD"), "{e}");
    }
}
