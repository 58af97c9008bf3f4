//! A MAVLink connection that never blocks the caller and never dies of a
//! bad packet.
//!
//! [`Link::poll`] returns the next decoded message or `None` when nothing is
//! waiting (the socket is read non-blocking, so a loop that polls until
//! `None` has drained it and acts on the freshest samples). Bytes that are
//! not a valid frame (garbage, bad CRC, unknown message ids) are skipped by
//! the decoder, which resynchronises one byte at a time; a frame that
//! decodes to an invalid message is counted in [`LinkStats::parse_errors`]
//! and skipped. Only a real I/O error (a closed TCP peer, a vanished serial
//! port) comes back as an error, for the caller to reconnect.

use std::io;
use std::net::UdpSocket;

use mavlink::error::MessageReadError;
use mavlink::{MavConnection, MavHeader, MavlinkVersion};

use crate::dialect::MavMessage;

/// What crossed the link.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct LinkStats {
    /// Messages decoded.
    pub received: u64,
    /// Messages sent.
    pub sent: u64,
    /// Frames that passed the CRC but did not decode (counted, skipped).
    pub parse_errors: u64,
    /// Sends that failed.
    pub send_errors: u64,
}

/// One MAVLink connection with our system and component ids.
pub struct Link {
    conn: mavlink::Connection<MavMessage>,
    header: MavHeader,
    /// Counters.
    pub stats: LinkStats,
}

impl Link {
    /// Opens a rust-mavlink address (`udpin:`, `udpout:`, `tcpout:`,
    /// `tcpin:`, `serial:PORT:BAUD`), speaking MAVLink 2 only unless
    /// `allow_v1`.
    pub fn open(address: &str, ids: (u8, u8), allow_v1: bool) -> io::Result<Link> {
        let conn = mavlink::connect::<MavMessage>(address)?;
        Ok(Link::with(conn, ids, allow_v1))
    }

    /// A `udpin` link on an already bound socket (tests bind port 0 and
    /// read the port back).
    pub fn udpin_socket(socket: UdpSocket, ids: (u8, u8), allow_v1: bool) -> io::Result<Link> {
        let cfg = mavlink::UdpConfig::from_socket(socket, mavlink::UdpMode::Udpin)?;
        let conn =
            mavlink::Connectable::connect::<MavMessage>(&mavlink::ConnectionAddress::Udp(cfg))?;
        Ok(Link::with(conn, ids, allow_v1))
    }

    fn with(mut conn: mavlink::Connection<MavMessage>, ids: (u8, u8), allow_v1: bool) -> Link {
        conn.set_protocol_version(MavlinkVersion::V2);
        conn.set_allow_recv_any_version(allow_v1);
        Link {
            conn,
            header: MavHeader {
                system_id: ids.0 as _,
                component_id: ids.1,
                sequence: 0,
            },
            stats: LinkStats::default(),
        }
    }

    /// Switches what this side sends to MAVLink 1 (only for old peers).
    pub fn send_v1(&mut self) {
        self.conn.set_protocol_version(MavlinkVersion::V1);
    }

    /// The next message, or `None` when nothing more is waiting.
    pub fn poll(&mut self) -> io::Result<Option<(MavHeader, MavMessage)>> {
        loop {
            match self.conn.try_recv() {
                Ok(m) => {
                    self.stats.received += 1;
                    return Ok(Some(m));
                }
                Err(MessageReadError::Parse(_)) => self.stats.parse_errors += 1,
                Err(MessageReadError::Io(e)) => {
                    return match e.kind() {
                        io::ErrorKind::WouldBlock | io::ErrorKind::TimedOut => Ok(None),
                        io::ErrorKind::Interrupted => continue,
                        _ => Err(e),
                    };
                }
            }
        }
    }

    /// Sends `bytes` as they are, for line-noise injection: 12 to 267
    /// bytes, of which byte 1 is overwritten with `len - 12` and the
    /// "signed" flag of byte 2 is cleared (the transport frames raw data by
    /// those two bytes). Anything else is refused with `InvalidInput`.
    pub fn send_noise(&mut self, bytes: &[u8]) -> io::Result<()> {
        let n = bytes.len();
        if !(12..=267).contains(&n) {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                "noise is 12 to 267 bytes",
            ));
        }
        let mut raw = mavlink::MAVLinkV2MessageRaw::new();
        let buf = raw.as_mut_slice();
        buf[..n].copy_from_slice(bytes);
        buf[1] = (n - 12) as u8;
        buf[2] &= !0x01;
        self.conn
            .send_raw(&mavlink::MAVLinkMessageRaw::V2(raw))
            .map(|_| ())
            .map_err(|e| io::Error::other(e.to_string()))
    }

    /// Sends one message (sequence numbers advance per message). A send
    /// that the OS would block is counted and dropped, as a radio drops it.
    pub fn send(&mut self, msg: &MavMessage) -> io::Result<()> {
        match self.conn.send(&self.header, msg) {
            Ok(_) => {
                self.stats.sent += 1;
                Ok(())
            }
            Err(mavlink::error::MessageWriteError::Io(e))
                if matches!(e.kind(), io::ErrorKind::WouldBlock) =>
            {
                self.stats.send_errors += 1;
                Ok(())
            }
            Err(mavlink::error::MessageWriteError::Io(e)) => {
                self.stats.send_errors += 1;
                Err(e)
            }
            Err(e) => {
                self.stats.send_errors += 1;
                Err(io::Error::other(e.to_string()))
            }
        }
    }
}

/// The rust-mavlink address to listen on for `listen`: a bare `HOST:PORT`
/// means `udpin:HOST:PORT` (what a SITL's port is given as); anything with
/// a rust-mavlink scheme is kept as it is.
pub fn listen_address(listen: &str) -> String {
    let scheme = listen.split(':').next().unwrap_or("");
    match scheme {
        "udpin" | "udpout" | "udpbcast" | "tcpin" | "tcpout" | "serial" => listen.to_owned(),
        _ => format!("udpin:{listen}"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bare_host_port_listens_on_udp() {
        assert_eq!(listen_address("127.0.0.1:14550"), "udpin:127.0.0.1:14550");
        assert_eq!(listen_address("tcpin:0.0.0.0:5760"), "tcpin:0.0.0.0:5760");
        assert_eq!(
            listen_address("udpout:10.0.0.2:14550"),
            "udpout:10.0.0.2:14550"
        );
    }
    use crate::msg;
    use std::time::{Duration, Instant};

    fn pair() -> (Link, Link, UdpSocket) {
        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        let port = sock.local_addr().unwrap().port();
        let server = Link::udpin_socket(sock, (1, 1), false).unwrap();
        let client = Link::open(&format!("udpout:127.0.0.1:{port}"), (255, 191), false).unwrap();
        let raw = UdpSocket::bind("127.0.0.1:0").unwrap();
        raw.connect(("127.0.0.1", port)).unwrap();
        (server, client, raw)
    }

    fn recv_within(link: &mut Link, d: Duration) -> Vec<MavMessage> {
        let end = Instant::now() + d;
        let mut got = Vec::new();
        while Instant::now() < end {
            match link.poll().unwrap() {
                Some((_, m)) => got.push(m),
                None => std::thread::sleep(Duration::from_millis(1)),
            }
        }
        got
    }

    #[test]
    fn empty_socket_polls_none() {
        let (mut server, _, _) = pair();
        assert!(server.poll().unwrap().is_none());
    }

    #[test]
    fn garbage_and_unknown_ids_do_not_desynchronise() {
        let (mut server, mut client, raw) = pair();
        // a frame with an unknown message id (0xABCDEF) and a plausible CRC
        let mut unknown = vec![
            0xFD, 4, 0, 0, 7, 42, 1, 0xEF, 0xCD, 0xAB, 1, 2, 3, 4, 0x12, 0x34,
        ];
        raw.send(&unknown).unwrap();
        // random garbage, including STX bytes and a frame cut in half
        let mut junk: Vec<u8> = (0..600u32)
            .map(|i| (i.wrapping_mul(2654435761) >> 7) as u8)
            .collect();
        junk[17] = 0xFD;
        junk[300] = 0xFE;
        raw.send(&junk).unwrap();
        client.send(&msg::gcs_heartbeat()).unwrap();
        unknown.truncate(7);
        // truncated frame: STX + length 4, nothing after
        raw.send(&unknown).unwrap();
        // a frame with a valid CRC whose HEARTBEAT type is no MAV_TYPE
        let bad = msg::undecodable_frame((9, 9), &msg::gcs_heartbeat());
        assert!(!bad.is_empty());
        raw.send(&bad).unwrap();
        for i in 0..5 {
            client.send(&msg::wpt_power(i, i as f32)).unwrap();
        }
        let got = recv_within(&mut server, Duration::from_millis(300));
        let powers: Vec<f32> = got
            .iter()
            .filter_map(|m| match m {
                MavMessage::NAMED_VALUE_FLOAT(d) => Some(d.value),
                _ => None,
            })
            .collect();
        assert!(got.iter().any(|m| matches!(m, MavMessage::HEARTBEAT(_))));
        assert_eq!(
            powers,
            [0.0, 1.0, 2.0, 3.0, 4.0],
            "every valid frame after the garbage decodes"
        );
    }

    #[test]
    fn mavlink1_is_ignored_unless_allowed() {
        let (mut server, _, raw) = pair();
        let hdr = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 0,
        };
        let mut v1 = Vec::new();
        mavlink::write_v1_msg(&mut v1, hdr, &msg::gcs_heartbeat()).unwrap();
        raw.send(&v1).unwrap();
        assert!(recv_within(&mut server, Duration::from_millis(100)).is_empty());

        let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
        let port = sock.local_addr().unwrap().port();
        let mut lenient = Link::udpin_socket(sock, (1, 1), true).unwrap();
        raw.send_to(&v1, ("127.0.0.1", port)).unwrap();
        assert_eq!(
            recv_within(&mut lenient, Duration::from_millis(100)).len(),
            1
        );
    }

    #[test]
    fn udpin_replies_to_the_last_sender() {
        let (mut server, mut client, _) = pair();
        client.send(&msg::gcs_heartbeat()).unwrap();
        assert!(!recv_within(&mut server, Duration::from_millis(100)).is_empty());
        server.send(&msg::wpt_power(0, 1.0)).unwrap();
        let back = recv_within(&mut client, Duration::from_millis(100));
        assert_eq!(back.len(), 1);
        assert_eq!(client.stats.received, 1);
    }
}
